name: person
description: "Paper 4.2.3 / Tables 20-22: one person walking from (1.0, 0.2) towards (5.0, 1.0) at 0.25 m/s (the paper's text) and on past it until the robot is at its goal; Mapping and Prediction on (PRRT*), persons found by the HOG detector. Table 23-25 (RRT*, no Prediction): `pillars experiment person` runs both."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [1.0, 0.2], goal: [5.0, 1.0], speed: 0.25, continue_past_goal: true}
config:
  # The robot follows this walker about 1 m behind him, where he is never whole in the image (head and feet
  # out of view): accept HOG's part-person windows (a leg; its centre is up to half a stride, 0.15-0.2 m, off)
  # rather than not seeing him at all.
  perception: {algo: hog, dt: 0.25, hog_min_above_horizon: 0.0}
  estimation: {mapping: {active: true}}
  prediction: {active: true}
