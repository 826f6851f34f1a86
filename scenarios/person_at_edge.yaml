name: person_at_edge
description: "A person stands still 0.65 m to the left of the robot's straight path, at (1.2, 1.05): at the start he is at the left edge of the camera's view (bearing 41 degrees, the image spans 42), partly outside the image, and he stays near the edge while the robot approaches. A robot that does not see him passes within its own footprint of him. Written for issue 10 (learned perception). The default configuration; the person detector is the variable of the detectors_ experiments."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [1.2, 1.05], goal: [1.2, 1.05], speed: 0.0, continue_past_goal: false}
