name: person_cross_left
description: "A person crosses the robot's path at right angles from the left: from (1.9, 2.6) to (1.9, -2.6) at 0.25 m/s, setting off with the robot, so he reaches the straight path (y = 0.63 at x = 1.9) about 8 s in, when the robot would be there. He enters the camera's view from its left edge. Written for issue 10 (learned perception): a detector that sees whole persons only near the image centre finds him late or not at all. The default configuration; the person detector is the variable of the detectors_ experiments."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [1.9, 2.6], goal: [1.9, -2.6], speed: 0.25, continue_past_goal: true}
