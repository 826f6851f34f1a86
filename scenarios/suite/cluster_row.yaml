name: cluster_row
description: "Three touching markers of the paper's size (radius 0.12 m) side by side across the straight path at x = 1.6, y = 0.2, 0.44, 0.68: one body 0.72 m wide to the camera. Mapped as one point with a fixed circle, the robot passes 'below' it through the lowest marker. Expected: reached, no collision."
goal: [3.0, 1.0]
objects:
  - {x: 1.6, y: 0.20, radius: 0.12}
  - {x: 1.6, y: 0.44, radius: 0.12}
  - {x: 1.6, y: 0.68, radius: 0.12}
