name: wall_closed
description: "Issue 11's closed wall: five touching objects of radius 0.3 m across the path at x = 1.5, y = -1.2 to 1.2, so no way to (3, 1) exists inside the work area (y -1..1). The robot must stop at a safe distance before the wall and the run end 'blocked'; one object mapped instead of five let the robot drive through the row. Expected: blocked, no collision."
goal: [3.0, 1.0]
objects:
  - {x: 1.5, y: -1.2, radius: 0.3}
  - {x: 1.5, y: -0.6, radius: 0.3}
  - {x: 1.5, y: 0.0, radius: 0.3}
  - {x: 1.5, y: 0.6, radius: 0.3}
  - {x: 1.5, y: 1.2, radius: 0.3}
