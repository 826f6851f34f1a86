name: person_head_on
description: "Head-on variant of paper 4.2.3, as in the original code's experiment notes (original-system.md b.1): one person walks towards the robot's start (0, 0) at 0.25 m/s along the straight line through its goal (3, 1), and on. He sets off with the robot from 0.67 m beyond the goal, (3.63, 1.21): standing on the goal he would block it for RRT* (a static circle), and a robot that never starts never starts him either; a fixed start time instead would make the encounter depend on how long the pipeline takes to come up. Mapping on (person tracker), Prediction on (PRRT*), CNN detector."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [3.63, 1.21], goal: [0.0, 0.0], speed: 0.25, continue_past_goal: true}
config:
  prediction: {active: true}      # the paper's variable (PRRT* on); everything else is the default
