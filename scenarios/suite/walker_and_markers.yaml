name: walker_and_markers
description: "Written after the suite as a layout nothing was tuned on: two markers (radius 0.15 m at (1.2, -0.1), 0.2 m at (2.0, -0.9)) near the way to (3, -0.8); a walker crosses diagonally at 0.45 m/s from (3.5, -2.2), behind the goal on the right, towards (-0.5, 1.0) and on, setting off 2 s after the robot, so that he meets it near the first marker. Expected: reached, no collision."
goal: [3.0, -0.8]
objects:
  - {x: 1.2, y: -0.1, radius: 0.15}
  - {x: 2.0, y: -0.9, radius: 0.2}
persons:
  - {start: [3.5, -2.2], goal: [-0.5, 1.0], speed: 0.45, start_time: 2.0}
