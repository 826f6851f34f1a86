name: goal_enclosed
description: "The goal (2.2, 0.3) inside a closed ring of nine touching markers (radius 0.2 m, centres on a circle of radius 0.6 m round the goal, 0.01 m between neighbours): the goal is free but cannot be reached. The far side of the ring is hidden behind the near side until the robot drives round. Expected: blocked, no collision."
goal: [2.2, 0.3]
objects:
  - {x: 2.800, y: 0.300, radius: 0.2}
  - {x: 2.660, y: 0.686, radius: 0.2}
  - {x: 2.304, y: 0.891, radius: 0.2}
  - {x: 1.900, y: 0.820, radius: 0.2}
  - {x: 1.636, y: 0.505, radius: 0.2}
  - {x: 1.636, y: 0.095, radius: 0.2}
  - {x: 1.900, y: -0.220, radius: 0.2}
  - {x: 2.304, y: -0.291, radius: 0.2}
  - {x: 2.660, y: -0.086, radius: 0.2}
