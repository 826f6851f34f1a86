name: narrow_passage
description: "A corridor 0.9 m wide between the surfaces (the robot is 0.5 m wide: 0.2 m each side) and 1.2 m long: two rows of touching markers (radius 0.15 m) at y = -0.6 and 0.6 from x = 1.0 to 1.9, closed to the work area's edges by markers at x = 1.0, so the only way to the goal (3, 0) is through it. Expected: reached, no collision."
goal: [3.0, 0.0]
objects:
  - {x: 1.0, y: 0.6, radius: 0.15}
  - {x: 1.3, y: 0.6, radius: 0.15}
  - {x: 1.6, y: 0.6, radius: 0.15}
  - {x: 1.9, y: 0.6, radius: 0.15}
  - {x: 1.0, y: -0.6, radius: 0.15}
  - {x: 1.3, y: -0.6, radius: 0.15}
  - {x: 1.6, y: -0.6, radius: 0.15}
  - {x: 1.9, y: -0.6, radius: 0.15}
  - {x: 1.0, y: 0.9, radius: 0.15}
  - {x: 1.0, y: 1.2, radius: 0.15}
  - {x: 1.0, y: -0.9, radius: 0.15}
  - {x: 1.0, y: -1.2, radius: 0.15}
