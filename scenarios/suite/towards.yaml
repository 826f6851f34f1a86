name: towards
description: "A person walks slowly towards the robot along its straight path at 0.2 m/s: from (4.0, 1.33), 1 m beyond the goal, through the goal towards (-1.0, -0.33) and on, setting off with the robot; if nobody gives way they meet about 2.2 m from the start, 10 s in, near the goal. Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [4.0, 1.33], goal: [-1.0, -0.33], speed: 0.2}
