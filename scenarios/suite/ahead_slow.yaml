name: ahead_slow
description: "A person walks ahead of the robot along its straight path, slower than it: from (1.09, 0.365), 0.65 m ahead of the robot's footprint, towards (4.7, 1.57) and on at 0.15 m/s, setting off with the robot (0.25 m/s), which catches up with him about 8 s in, 1.7 m out; he walks through the goal about 14 s in. The robot must keep its distance behind him or pass him. (He started 0.45 m ahead before the lock-step robot: inside the app's 0.5-m ultrasonic stop the app lets the robot neither drive nor turn, so its first drive, which sets him off, never came.) Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [1.09, 0.365], goal: [4.7, 1.57], speed: 0.15}
