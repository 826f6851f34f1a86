name: person
description: "Paper 4.2.3 / Tables 20-22: one person walking from (1.0, 0.2) towards (5.0, 1.0) at 0.25 m/s (the paper's text) and on past it until the robot is at its goal; Mapping and Prediction on (PRRT*), persons found by the project's CNN detector (perception.algo cnn; the paper used OpenPifPaf, a CNN too). Table 23-25 (RRT*, no Prediction): `pillars experiment person` runs both."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [1.0, 0.2], goal: [5.0, 1.0], speed: 0.25, continue_past_goal: true}
config:
  prediction: {active: true}      # the paper's variable (PRRT* on); everything else is the default
