name: mixed_sizes_clear
description: "Four objects of radius 0.15, 0.25, 0.4 and 0.08 m in the way to (3, 1): (1.0, 0.1), (1.5, 0.75), (2.1, -0.6) and (2.5, 0.55); the way between the second and the third is 0.83 m wide between their surfaces. Each obstacle must be inflated by its own size. The first object's surface is 0.6 m from the robot's front at the start, outside the lock-step app's ultrasonic stop (mixed_sizes has it 0.2 m nearer). Expected: reached, no collision."
goal: [3.0, 1.0]
objects:
  - {x: 1.0, y: 0.10, radius: 0.15, height: 0.6}
  - {x: 1.5, y: 0.75, radius: 0.25, height: 0.7}
  - {x: 2.1, y: -0.60, radius: 0.40, height: 0.8}
  - {x: 2.5, y: 0.55, radius: 0.08, height: 0.4}
