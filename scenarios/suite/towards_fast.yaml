name: towards_fast
description: "A person walks fast towards the robot at 1.0 m/s on a line 0.3 m to the left of its straight path (the bodies would overlap by 0.2 m): from (5.6, 2.18), 6 m out, towards (-1.04, -0.03) and on, setting off with the robot; they would meet about 1 m from the start, 5 s in. The robot must step aside in time. Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [5.6, 2.18], goal: [-1.04, -0.03], speed: 1.0}
