name: person_head_on
description: "Head-on variant of paper 4.2.3, as in the original code's experiment notes (original-system.md b.1): one person walks from the robot's goal (3, 1) towards its start (0, 0) at 0.25 m/s and on. Mapping on, Prediction on (PRRT*), HOG detector."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [3.0, 1.0], goal: [0.0, 0.0], speed: 0.25, continue_past_goal: true}
config:
  perception: {algo: hog, dt: 0.25, hog_pad_frac: 0.3}      # padded near pass: persons down to 1.3 m
  estimation: {mapping: {active: true}}
  prediction: {active: true}
