name: front_diagonal
description: "A person comes diagonally from the front left at 0.5 m/s: he stands at (4.0, 2.4) in view, sets off 2.85 s after the robot and walks through (1.8, 0.6) on the straight path, 8.55 s in, when the robot would be there, towards (-0.4, -1.2) and on. (The shipped person_crossing comes from the front right at 0.25 m/s.) Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [4.0, 2.4], goal: [-0.4, -1.2], speed: 0.5, start_time: 2.85}
