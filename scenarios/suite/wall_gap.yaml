name: wall_gap
description: "A wall across the work area at x = 1.5: touching markers of radius 0.15 m (0.3 m apart) from y = -1.35 to 1.45 with one gap, 1.0 m clear between the surfaces, from y = -0.3 to 0.7 (the robot is 0.5 m wide). The way to (3, 1) goes through the gap. Expected: reached, no collision."
goal: [3.0, 1.0]
objects:
  - {x: 1.5, y: -1.35, radius: 0.15}
  - {x: 1.5, y: -1.05, radius: 0.15}
  - {x: 1.5, y: -0.75, radius: 0.15}
  - {x: 1.5, y: -0.45, radius: 0.15}
  - {x: 1.5, y: 0.85, radius: 0.15}
  - {x: 1.5, y: 1.15, radius: 0.15}
  - {x: 1.5, y: 1.45, radius: 0.15}
