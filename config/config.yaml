# slipstudy configuration. Every key is declared (type, default, description) in
# config/schemas/config.schema.yaml and validated when the workflow is parsed.
raw_dir: raw            # where the test drives live (one folder each); never written to
results_dir: results    # where every output goes
fork_server: true       # local jobs forked from one process that imported the libraries once (false: one interpreter per job)

robots:
  leo_rover:
    # Table 1 of Jaskot & Posiadala (2021)
    wheel_radius_m: 0.064
    weight_N: 61.0
    effective_torque_Nm: 0.133
    mu_longitudinal: 0.7      # mu_w
    mu_transverse: 0.7        # mu_p
    rolling_resistance: 0.0   # f of eq. (6); the paper folds it into the effective torque
    reference_run_time_s: 9.141
    # LEO Rover geometry
    wheelbase_m: 0.305
    track_m: 0.358
    body_length_m: 0.414
    body_width_m: 0.438
    max_speed_mps: 0.4        # the LEO Rover's top speed (checks: speed_beyond_limit)
  polimi_omni:
    # Politecnico di Milano Robotics course 2022, project 1 (four mecanum wheels, rollers at
    # 45 degrees in an X); the course's nominal values, "could be a bit off" for r and N
    kinematics: mecanum
    wheel_radius_m: 0.07
    wheelbase_m: 0.400        # 2 l, l = 0.200 m (wheel position along x)
    track_m: 0.338            # 2 w, w = 0.169 m (wheel position along y)
    ticks_per_rev: 210        # N = 42 counts per motor revolution x gear ratio T = 5

tracking:
  search_radius_px: 24        # half-size of the search window around the predicted position
  reacquire_radius_px: 96     # widened search after a loss
  lost_score: 0.6             # normalised-correlation score below which a frame is `lost`
  reacquire_score: 0.8        # after a lost frame, the score a match needs to end the loss
  template_update_low: 0.80   # replace the template only on fair matches, between these two scores
  template_update_high: 0.95
  lk_model: affine            # sub-pixel alignment warp: affine (size/perspective may change) | similarity | scale | translation
  lk_plane: true              # with a homography calibration, align in the calibration plane (exact perspective)
  template_scale: 1.6         # template half-size, in marker radii
  subpixel: lk                # lk (key-template alignment) | quadratic | gaussian | centroid
  lk_iterations: 12           # Lucas-Kanade iterations per frame (at most)
  lk_max_shift_px: 1.5        # LK result rejected if further than this from the peak fit
  progress_min_frames: 300    # progress bar on stderr from this many frames on
  min_template_contrast: 8.0  # grey-level spread the patch at the click must have, or there is no marker there
  jump_gate_radii: 1.5        # a match further than this (marker radii) from the prediction is not the marker...
  jump_gate_growth_radii: 0.5 # ...plus this per frame missed...
  far_match_score: 0.95       # ...unless it scores at least this
  centre: mark                # follow the centre of the round mark (the click only seeds the search) | click (exactly the clicked point)
  snap_start: false           # with centre: click, move the click to the marker's centre of point symmetry
  # lost-target tests (docs/tracking.md): a match must pass more than its score
  search_speed_frac: 0.75     # search window >= this fraction of the predicted motion per frame (fast targets)
  gate_speed_frac: 0.75       # the motion gate widens by this fraction of the predicted motion
  moving_radii: 1.0           # moving from this many marker radii per frame: stop and background tests apply
  stop_fraction: 0.25         # a match moving less than this fraction of the predicted motion is `stopped`
  background_score: 0.9       # a match already at that place in the previous frame is `background`
  appearance_score: 0.4       # the aligned key template must correlate this much with the match
  motion_memory_frames: 5     # frames without a found one after which the whole frame is searched
  candidates: 5               # peaks tested per search window ...
  redetect_candidates: 8      # ... and per wide search (first frame, whole-frame re-detection)
  ambiguity_margin: 0.05      # look-alikes scoring within this of the best: the nearest to the prediction
  ambiguity_ratio: 0.5        # look-alikes are `ambiguous` unless one is clearly nearest the prediction
  motion_weight: 0.5          # within the gate, score - this * (distance / gate)^2 (the motion's prior)

trajectory:
  savgol_window_s: 0.25       # Savitzky-Golay window for positions, speed and acceleration
  savgol_polyorder: 3
  max_gap_s: 0.2              # lost-frame gaps longer than this split the smoothing into segments

sync:
  max_offset_s: 10.0          # search range of the clock offset
  motion_threshold_mps: 0.03  # below this, the robot is at rest
  min_correlation: 0.5        # weakest acceptable coarse cross-correlation of the speeds
  coarse_step_s: 0.01         # grid step of the coarse cross-correlation
  refine_range_s: 0.1         # half-width of the fine least-squares scan around the coarse offset
  onset_reach_wheels_m: 0.01  # start-of-motion fit of the wheels: samples until they are this far from rest
  onset_max_rise_s: 0.08      # the wheels' start: their acceleration's rise time is fitted up to this
  onset_reach_body_m: 0.04    # start-of-motion fit of the tracked marker: samples until it is this far from rest
  edge_tolerance_s: 0.04      # slip fit and start-of-motion match further apart than this: the slip model failed

slip:
  rest_speed_mps: 0.02        # both speeds below this: `rest`, slip ratio 0
  cruise_accel_mps2: 0.08     # |dv/dt| below this while moving: `cruise`
  min_phase_s: 0.2            # shorter phase segments are merged into a neighbour (no flicker)
  accel_window_s: 0.2         # window of the local fit giving d|v_cmd|/dt for the phase rule
  track_accel_window_s: 0.5   # window of the local fit giving dv_track/dt (cruise only where the body is steady too)

checks:                       # thresholds of the named checks in the stage JSONs (docs/formats.md)
  max_lost_run_s: 0.5         # the marker lost for longer than this in one run: marker_lost_run
  max_lost_fraction: 0.2      # ...or in more than this fraction of the frames: marker_lost_fraction
  jump_radii: 2.0             # a step between visible frames above this many marker radii per frame: marker_jump
  calibration_residual_px: 2.0  # RMS residual of the calibration points above this: calibration_residual
  speed_margin: 0.25          # tracked speed above max_speed_mps by more than this fraction: speed_beyond_limit
  accel_margin: 0.5           # tracked acceleration above max_accel_mps2 (default mu_longitudinal * g) by this: acceleration_beyond_limit
  static_fraction: 0.2        # tracked path below this fraction of the wheels' distance: marker_static
  sync_uncertainty_s: 0.05    # sync uncertainty above this: sync_uncertain
  cruise_slip: 0.1            # |mean cruise slip| above this...
  cruise_slip_spread: 0.5     # ...with its spread (std) below this fraction of it...
  speed_gain_tolerance: 0.1   # ...and |cruise speed gain - 1| above this: cruise_slip_constant
  envelope_margin: 0.1        # predicted drive beyond its training drives' max by more than this fraction: prediction_outside_training

fit:
  knots_per_phase: 4          # torque profile knots placed inside each accelerate/cruise/brake phase
  fit_rolling_resistance: false
  max_nfev: 400
  yaw_rate_weight_m: 0.18     # yaw-rate residual (rad/s) times this length joins the speed residuals (m/s)
  yaw_min_speed_mps: 0.05     # the tracked course rate is used only above this speed
  heading_distance_m: 0.10    # initial heading: direction to the first sample this far from the start
  sides: auto                 # auto | symmetric | independent torque course per side (auto: independent if the course turns)
  turn_min_rad: 0.1           # auto: 5-95 % range of the tracked course angle above which the drive turns

model:
  rk4_step_s: 0.001           # fixed RK4 step of the paper model (docs/model.md, "The step")
  sign_smoothing_mps: 0.001   # lower bound of the stick-slip band of sign(); raised with the step (fit.json: sign_smoothing_effective_mps)

prediction:                   # models fitted across the drives of a robot/surface (study/odometry.json, study/surfaces.json, prediction)
  heading_distance_m: 0.10    # initial heading of a prediction: align the predicted and tracked directions at this distance from the start
  max_nfev: 200               # evaluations of a joint fit (at most)
  max_folds: 8                # up to this many drives on a surface: leave one out; more: k-fold with this many folds (docs/model.md)
  max_training_drives: 16     # a fold is fitted on at most this many of its training drives, chosen by id (0: all; docs/model.md)
  slip_speed_floor_mps: 0.01  # slip model: reference-speed floor of the slips (regularises rest; docs/model.md)
  slip_max_step_s: 0.005      # slip model: largest RK4 step (shrinks further where the tyres are stiff; docs/model.md)
