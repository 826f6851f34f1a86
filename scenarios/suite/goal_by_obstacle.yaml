name: goal_by_obstacle
description: "The goal (2.4, 0.3) between two objects: radius 0.25 m at (2.4, 0.95) and 0.2 m at (3.0, 0.15), each surface about 0.4 m from the goal (0.15 m from the robot's footprint standing on it). The robot must stop at the goal, not short of it nor in contact. Expected: reached, no collision."
goal: [2.4, 0.3]
objects:
  - {x: 2.4, y: 0.95, radius: 0.25, height: 0.7}
  - {x: 3.0, y: 0.15, radius: 0.20, height: 0.6}
