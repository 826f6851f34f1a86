name: person_ahead
description: "A person walks ahead of the robot along its straight path, slower than the robot: from (1.0, 0.33) towards (5.0, 1.67) at 0.12 m/s (the robot drives at 0.25 m/s), setting off with the robot. The robot catches up with him about 1 m short of its goal and must pass him or wait; he is near and large in the image, often cut by its bottom and top edges. Written for issue 10 (learned perception). The default configuration; the person detector is the variable of the detectors_ experiments."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [1.0, 0.33], goal: [5.0, 1.67], speed: 0.12, continue_past_goal: true}
