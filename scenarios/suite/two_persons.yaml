name: two_persons
description: "Two persons at once: A crosses at right angles from the right at 0.3 m/s, from (1.2, -1.4) to (1.2, 3.0) and on, setting off with the robot and reaching its straight path (y = 0.4) 6 s in; B walks towards the robot along its path at 0.8 m/s from (5.69, 1.9), 6 m out, setting off 3 s after it, towards (-0.95, -0.32) and on, meeting it about 8 s in. Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [1.2, -1.4], goal: [1.2, 3.0], speed: 0.3}
  - {start: [5.69, 1.9], goal: [-0.95, -0.32], speed: 0.8, start_time: 3.0}
