name: person
description: "Paper 4.2.3 / Tables 20, 23: one person walking from (1.0, 0.2) towards (5.0, 1.0) at 0.25 m/s; Mapping and Prediction on (PRRT*)."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [1.0, 0.2], goal: [5.0, 1.0], speed: 0.25}
config:
  estimation: {mapping: {active: true}}
  prediction: {active: true}
