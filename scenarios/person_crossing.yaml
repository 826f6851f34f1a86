name: person_crossing
description: "Crossing variant of paper 4.2.3: one person walks across the straight path from (2.0, -1.0) to (1.4, 2.0) at 0.25 m/s, timed to meet the robot near the middle of its way, so a planner that only knows where the person is now (RRT*) steers into where the person will be; PRRT* (Prediction on) plans against the predicted track. Mapping on, HOG detector."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [2.0, -1.0], goal: [1.4, 2.0], speed: 0.25, continue_past_goal: true}
config:
  # HOG loses a person nearer than ~1.7 m in a 320x240 frame: padding the image finds near persons (2x CPU),
  # and predictions outlive the short detection gaps (stale_after 3 s, as mapping's forget_after_person).
  # The velocity is fitted over the last 5 map positions (the tracker's filtered ones) and predicted 4 s ahead,
  # and the planner reads 4 s of it: the robot meets the crossing person 3-6 s after it last sees him (he
  # walks out of the camera's view as the robot turns to its goal), so the prediction's growing σ matters.
  perception: {algo: hog, dt: 0.25, hog_pad_frac: 0.3}
  estimation: {mapping: {active: true, algo: tracking}}
  prediction: {active: true, stale_after: 3.0, n_past: 5, horizon: 4.0, n_pred: 4}
  planning: {horizon: 4.0}
