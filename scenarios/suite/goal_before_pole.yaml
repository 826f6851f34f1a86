name: goal_before_pole
description: "The goal (2.0, 0.0) on the straight way from the start, a thin pole (radius 0.06 m, 1.2 m tall) 0.5 m beyond it on the same line: standing on the goal facing the way it came, the robot has the pole 0.19 m from its footprint, under the lock-step app's 0.5 m ultrasonic stop. It must arrive on a heading that keeps the pole out of the beam. Expected: reached, no collision."
goal: [2.0, 0.0]
objects:
  - {x: 2.5, y: 0.0, radius: 0.06, height: 1.2}
