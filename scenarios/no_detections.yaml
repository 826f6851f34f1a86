name: no_detections
description: "Paper 4.2.1 / Table 14: no obstacles, Mapping and Prediction off; the goal needs a heading change."
duration_max: 60.0
goal: [3.0, 1.0]
config:
  estimation: {mapping: {active: false}}
  prediction: {active: false}
