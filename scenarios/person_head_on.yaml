name: person_head_on
description: "Head-on variant of paper 4.2.3, as in the original code's experiment notes (original-system.md b.1): one person walks from the robot's goal (3, 1) towards its start (0, 0) at 0.25 m/s and on. Mapping on (person tracker), Prediction on (PRRT*), HOG detector. The person sets off 4 s after the simulation starts, whether the robot moves or not: a person standing on the goal blocks it for RRT* (a static circle), so waiting for the robot's first motion would wait for ever."
duration_max: 90.0
goal: [3.0, 1.0]
persons:
  - {start: [3.0, 1.0], goal: [0.0, 0.0], speed: 0.25, continue_past_goal: true, start_with_robot: false,
     start_time: 4.0}
config:
  # As person_crossing: the padded near pass finds persons down to 1.3 m; the robot swerves and he leaves the
  # view beside it, so predictions outlive the gap (stale_after 3 s) and are read 4 s ahead.
  perception: {algo: hog, dt: 0.25, hog_pad_frac: 0.3}
  estimation: {mapping: {active: true, algo: tracking}}
  prediction: {active: true, stale_after: 3.0, n_past: 5, horizon: 4.0, n_pred: 4}
  planning: {horizon: 4.0}
