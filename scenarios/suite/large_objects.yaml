name: large_objects
description: "Two large objects (radius 0.4 m and 0.3 m, the top of issue 11's range): A at (1.0, 0.6) covers the straight path and leaves no way above it inside the work area (y <= 1), so the robot must pass below; B at (2.3, 0.05) then stands below the way back up to (3, 1). An obstacle kept as a point on its front face with a fixed circle is entered here. Expected: reached, no collision."
goal: [3.0, 1.0]
objects:
  - {x: 1.0, y: 0.60, radius: 0.40, height: 0.8}
  - {x: 2.3, y: 0.05, radius: 0.30, height: 0.7}
