name: cross_left
description: "A person crosses the straight path at right angles from the left at 0.6 m/s: he stands at (1.5, 2.5), outside the camera's view, sets off 4.0 s after the robot and walks to (1.5, -3.0) and on, reaching the path (y = 0.5) 7.3 s in, when the robot would be there. Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [1.5, 2.5], goal: [1.5, -3.0], speed: 0.6, start_time: 4.0}
