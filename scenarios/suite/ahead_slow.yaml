name: ahead_slow
description: "A person walks ahead of the robot along its straight path, slower than it: from (0.9, 0.3), 0.45 m ahead of the robot's footprint, towards (4.7, 1.57) and on at 0.15 m/s, setting off with the robot (0.25 m/s), which catches up with him about 7 s in, 1.5 m out; he walks through the goal about 15 s in. The robot must keep its distance behind him or pass him. Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [0.9, 0.3], goal: [4.7, 1.57], speed: 0.15}
