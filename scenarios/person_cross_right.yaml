name: person_cross_right
description: "A person crosses the robot's path at right angles from the right: from (1.9, -1.4) to (1.9, 3.8) at 0.25 m/s, setting off with the robot, so he reaches the straight path (y = 0.63 at x = 1.9) about 8 s in, when the robot would be there. He enters the camera's view from its right edge. Written for issue 10 (learned perception); the mirror of person_cross_left. The default configuration; the person detector is the variable of the detectors_ experiments."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [1.9, -1.4], goal: [1.9, 3.8], speed: 0.25, continue_past_goal: true}
