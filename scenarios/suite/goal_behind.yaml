name: goal_behind
description: "The goal (-1.5, -0.5) lies behind the robot (it starts facing +x): it must turn round before it sees the way. A marker stands in front at (1.0, 0.1), seen at the start and out of the way, and one beside the way back at (-0.7, 0.4), 0.6 m from the straight line and unseen until the robot has turned. The room reaches behind the start (work_area). Expected: reached, no collision."
goal: [-1.5, -0.5]
work_area: [-2.5, 1.5, -1.5, 1.5]
objects:
  - {x: 1.0, y: 0.1, radius: 0.12}
  - {x: -0.7, y: 0.4, radius: 0.12}
