name: gap_two_sizes
description: "A 0.15 m and a 0.4 m object across the way at x = 1.5, (1.5, 0.85) and (1.5, -0.6): a gap of 0.9 m between their surfaces (the robot 0.5 m wide) centred 0.25 m off the straight line to the goal (3, 0), the only way inside the work area. Expected: reached, no collision."
goal: [3.0, 0.0]
objects:
  - {x: 1.5, y: 0.85, radius: 0.15, height: 0.6}
  - {x: 1.5, y: -0.60, radius: 0.40, height: 0.8}
