name: cluster_pair
description: "Two touching objects (radius 0.2 m, centres 0.4 m apart) one behind the other on the straight path, at (1.2, 0.4) and (1.58, 0.53): the front one hides most of the back one, so the pair must be mapped as two bodies or as one of its true length, never as one small point. Expected: reached, no collision."
goal: [3.0, 1.0]
objects:
  - {x: 1.20, y: 0.40, radius: 0.2, height: 0.6}
  - {x: 1.58, y: 0.53, radius: 0.2, height: 0.6}
