# Pillars configuration: every parameter of the paper's Tables 3, 5, 7, 9, 11 and 13, SI units.
# Field meanings and sources: common/config.py. A misspelt or out-of-range key stops the service naming the field.
# Regenerate after adding a field: python -m common.config --write-defaults
namespace: loomo
transport:
  router_listen: tcp/127.0.0.1:7447
  connect: tcp/127.0.0.1:7447
robot:
  wheelbase: 0.57
  v_max_physical: 2.0
  v_max: 0.5
  w_max: 1.0
  footprint_radius: 0.25
  host: 127.0.0.1
  base_port: 8080
  image_downscale: 2
  camera_fov_half: 0.47
  command_timeout: 0.5             # the robot side stops on its own when no command frame comes for this long [s]
  app_loop: lockstep               # the simulated robot app's socket loop: lockstep (paper-era app) or stream
  ultrasonic_half_angle: 0.26
  ultrasonic_range: 1.5
  ultrasonic_stop: 0.5             # the lock-step app: under this front range no forward motion, no turning [m]
clock:
  rate: 1.0
  epoch: 0.0
  mode: wall
perception:
  dt: 0.1
  react: false
  algo: cnn
  cnn_weights: ''
  cnn_score_threshold: 0.35
  cnn_threads: 1
  max_boxes: 5
  min_box_area_px: 12
  horizon_row: 0.525
  hog_upscale: 1.25
  hog_scale: 1.05
  hog_hit_threshold: -0.3
  hog_win_stride: 8
  hog_pad_frac: 0.0
  hog_nms_iou: 0.3
  hog_body_frac:
  - 0.5
  - 0.8
  hog_min_above_horizon: 0.4
  hog_near_scale: 0.6
estimation:
  dt: 0.05
  algo: default
  ekf:
    sigma_xy: 0.02
    sigma_theta: 0.02
    sigma_v: 0.05
    sigma_w: 0.05
    sigma_accel: 0.5
    sigma_alpha: 1.0
    max_gap: 1.0
  state_timeout: 0.5
  restart_jump_min: 1.0
  restart_turn_min: 1.0
  on_restart: continue
  mapping:
    active: true
    dt: 0.05
    react: false
    algo: tracking
    range_max: 10.0
    motion_max: 0.5
    forget_after: 30.0
    alpha: 0.5
    min_obs: 3
    confirm_window: 1.5
    forget_after_person: 3.0
    weak_obs: 10
    weak_forget_after: 3.0
    clear_range: 4.0
    person_meas_std: 0.1
    person_accel_std: 0.3
    person_speed0_std: 0.7
    person_speed_max: 2.0
prediction:
  active: true
  dt: 0.2
  react: false
  algo: linear
  horizon: 4.0
  n_pred: 4
  n_past: 5
  stale_after: 3.0
  sigma_p: 0.05
  sigma_v_min: 0.1
  track_memory: 1.0
  lstm_weights: ''
  lstm_threads: 1
  lstm_cover_linear: true
planning:
  dt: 0.9
  react: false
  algo: prrt_star
  speed: 0.25
  goal:
  - 3.0
  - 1.0
  horizon: 4.0
  work_area:
  - 0.0
  - 3.0
  - -1.0
  - 1.0
  d_max: 0.2
  psi_max: 0.8
  max_iter: 700
  max_iter_unfound: 4000       # nothing in the goal region after max_iter: search on, within time_budget, up to this
  goal_sample_rate: 0.05
  rewire_gamma: 3.0
  rewire_max: 0.4
  goal_tolerance: 0.2
  arrive_tolerance: 0.15
  safety_radius_object: 0.5
  safety_radius_person: 0.6
  margin_object: 0.13
  margin_person: 0.1
  sigma_scale: 1.0
  person_radius_max: 1.2
  time_budget: 0.5
  seed: 0
  search_margin: 0.03
  fallback_radius_scale: 0.8
  smooth_rms:
  - 0.05
  - 0.03
  - 0.015
  improvement: 0.1
  max_offset: 0.35
  input_timeout: 1.0
control:
  dt: 0.25
  react: false
  algo: mpc
  horizon: 1.5
  n_states: 3
  w_q: 0.55
  w_dr: 0.45
  q:
  - 0.3
  - 0.3
  - 0.4
  dr:
  - 0.5
  - 0.5
  e_max:
  - 0.2
  - 0.2
  - 0.05236
  dv_max: 0.25
  dw_max: 0.5
  path_timeout: 3.0
  state_timeout: 0.5
  qp_solver: qpoases
  sqp_tol: 0.01
  sqp_max_iter: 30
gateway:
  command_period: 0.05
  command_deadline: 0.6
  box_deadline: 0.3
  reconnect_min: 0.2
  reconnect_max: 5.0
safety:
  active: true
  decel: 1.0
  latency: 0.25
  margin: 0.01
  v_unseen: 0.15
  seen_time: 0.6
  look_ahead: 3.0
  perception_warmup: 1.5
  see_range: 6.0
  state_timeout: 0.5
  obstacle_timeout: 1.0
  v_degraded: 0.15
  person_speed_unseen: 1.0
  person_accel_unseen: 1.0
  unseen_memory: 4.0
  known_ground: false
  look_wait: 1.0
  v_back: 0.25
  scan_angle: 1.1
  ultrasonic_margin: 0.1
