name: cross_right
description: "Issue 11's crossing from the right: a person walks at right angles from (2.5, -2.0) to (2.5, 3.0) and on at 0.4 m/s, setting off 4.4 s after the robot so he reaches its straight path (y = 0.83) 11.5 s in, when the robot would be there; he enters the view from its right edge. Expected: reached, no collision."
goal: [3.0, 1.0]
persons:
  - {start: [2.5, -2.0], goal: [2.5, 3.0], speed: 0.4, start_time: 4.4}
