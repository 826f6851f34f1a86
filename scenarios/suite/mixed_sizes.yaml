name: mixed_sizes
description: "Four objects of radius 0.15, 0.25, 0.4 and 0.08 m in the way to (3, 1): (0.8, 0.1), (1.5, 0.75), (2.1, -0.6) and (2.5, 0.55); the way between the second and the third is 0.83 m wide between their surfaces. Each obstacle must be inflated by its own size. The first object's surface is 0.41 m from the robot's front at the start: inside the lock-step app's ultrasonic stop (0.5 m), where the app lets the robot neither drive nor turn, so there is no way to the goal for this robot (mixed_sizes_clear is the same world with that object 0.2 m further). Expected: blocked (held from the start, said as such), no collision."
goal: [3.0, 1.0]
objects:
  - {x: 0.8, y: 0.10, radius: 0.15, height: 0.6}
  - {x: 1.5, y: 0.75, radius: 0.25, height: 0.7}
  - {x: 2.1, y: -0.60, radius: 0.40, height: 0.8}
  - {x: 2.5, y: 0.55, radius: 0.08, height: 0.4}
