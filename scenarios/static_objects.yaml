name: static_objects
description: "Paper 4.2.2 / Table 17: three static objects (markers) on the straight path; The default configuration (Mapping and Prediction on); the paper ran it with Prediction off, which the static_objects experiment sets."
duration_max: 90.0
goal: [3.0, 1.0]
objects:
  - {x: 0.9, y: 0.30}
  - {x: 1.6, y: 0.53}
  - {x: 2.3, y: 0.77}
