name: cross_right_fast
description: "A person runs across the path at right angles from the right at 1.0 m/s: from (2.0, -2.5), 6.2 s after the robot sets off, to (2.0, 3.5) and on, reaching the straight path (y = 0.67) 9.4 s in, when the robot would be there. He is in view for about 2 s before. Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [2.0, -2.5], goal: [2.0, 3.5], speed: 1.0, start_time: 6.2}
