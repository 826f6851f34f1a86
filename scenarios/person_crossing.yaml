name: person_crossing
description: "Crossing variant of paper 4.2.3: one person walks diagonally across the straight path, from (2.8, -0.2) in front of the robot to the right towards (0.2, 1.3) behind it on the left, at 0.25 m/s, and meets the robot about 6 s after it starts if nobody gives way; the camera sees him for about 4 s before. A planner that only knows where the person is now (RRT*) steers into where he will be; PRRT* (Prediction on) plans against the predicted track. Mapping on (person tracker), CNN detector. (Crossings at right angles from either side are the layouts person_cross_left / person_cross_right.)"
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [2.8, -0.2], goal: [0.2, 1.3], speed: 0.25, continue_past_goal: true}
config:
  prediction: {active: true}      # the paper's variable (PRRT* on); everything else is the default
