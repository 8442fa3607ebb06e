$schema: "https://json-schema.org/draft/2020-12/schema"
title: slipstudy workflow configuration (config/config.yaml)
type: object
additionalProperties: false
required: [raw_dir, results_dir, robots, tracking, trajectory, sync, slip, fit, model]
properties:
  raw_dir: {type: string, default: raw, description: folder holding one sub-folder per test drive; read only}
  results_dir: {type: string, default: results, description: folder receiving every output}
  fork_server:
    type: boolean
    default: true
    description: >-
      local runs only: the stages run as children forked from one process that imported their
      libraries once (pipeline.forkserver), about half of a drive's CPU; same results. false: every
      job a new interpreter; a cluster run ignores it (each job runs in its own process)
  robots:
    type: object
    minProperties: 1
    description: robot parameter sets, referred to by `robot:` in drive.yaml
    additionalProperties:
      type: object
      additionalProperties: false
      # a skid-steer robot needs everything the paper's model uses; a mecanum robot its geometry
      if: {properties: {kinematics: {const: mecanum}}, required: [kinematics]}
      then: {required: [wheel_radius_m, wheelbase_m, track_m]}
      else:
        required: [wheel_radius_m, weight_N, effective_torque_Nm, mu_longitudinal, mu_transverse,
                   wheelbase_m, track_m, body_length_m, body_width_m]
      properties:
        kinematics: {type: string, enum: [skid_steer, mecanum], default: skid_steer, description: "skid_steer (the paper's model: wheels drive straight ahead) or mecanum (rollers at 45 degrees in an X: the body also moves sideways; the skid-steer dynamic models do not apply)"}
        ticks_per_rev: {type: number, exclusiveMinimum: 0, maximum: 1000000000, description: "nominal encoder counts per wheel revolution (documentation; drive.yaml encoder.ticks_per_rev is what is used)"}
        wheel_radius_m: {type: number, exclusiveMinimum: 0, maximum: 10, description: nominal drive wheel radius r_k}
        weight_N: {type: number, exclusiveMinimum: 0, maximum: 10000000, description: weight G of the robot}
        effective_torque_Nm: {type: number, minimum: 0, maximum: 100000, description: effective drive torque M_ne of Table 1 (start value of the fit)}
        mu_longitudinal: {type: number, minimum: 0, maximum: 10, description: longitudinal Coulomb friction coefficient mu_w}
        mu_transverse: {type: number, minimum: 0, maximum: 10, description: transverse Coulomb friction coefficient mu_p}
        rolling_resistance: {type: number, minimum: 0, maximum: 1, default: 0.0, description: motion resistance coefficient f of eq. (6)}
        reference_run_time_s: {type: number, exclusiveMinimum: 0, maximum: 86400, description: run time of the paper's reference drive}
        wheelbase_m: {type: number, exclusiveMinimum: 0, maximum: 100, description: distance between front and rear axles}
        track_m: {type: number, exclusiveMinimum: 0, maximum: 100, description: distance between left and right wheel centres}
        body_length_m: {type: number, exclusiveMinimum: 0, maximum: 100, description: body length, used for the yaw inertia}
        body_width_m: {type: number, exclusiveMinimum: 0, maximum: 100, description: body width, used for the yaw inertia}
        max_speed_mps: {type: number, exclusiveMinimum: 0, maximum: 100, description: "the robot's top speed; tracked speed far above it is a set-up error (check speed_beyond_limit); absent: not checked"}
        max_accel_mps2: {type: number, exclusiveMinimum: 0, maximum: 1000, description: "the robot's largest acceleration (check acceleration_beyond_limit); default mu_longitudinal * 9.81 (friction limit of four driven wheels)"}
        yaw_inertia_kgm2: {type: number, exclusiveMinimum: 0, maximum: 10000000, description: yaw moment of inertia I_z; default from a uniform box}
        com_x_m: {type: number, minimum: -100, maximum: 100, default: 0.0, description: centre-of-mass offset forward of the geometric centre (static normal loads)}
        com_y_m: {type: number, minimum: -100, maximum: 100, default: 0.0, description: centre-of-mass offset left of the geometric centre (static normal loads)}
  tracking:
    type: object
    additionalProperties: false
    properties:
      search_radius_px: {type: number, exclusiveMinimum: 0, maximum: 5000, default: 24}
      reacquire_radius_px: {type: number, exclusiveMinimum: 0, maximum: 10000, default: 96}
      lost_score: {type: number, minimum: 0, maximum: 1, default: 0.6, description: "score (normalised correlation over the marker's circular window at the match) below which a frame is lost"}
      reacquire_score: {type: number, minimum: 0, maximum: 1, default: 0.8, description: "after a lost frame, a match must score at least this to end the loss (a half-hidden marker or the floor must not be taken for it)"}
      template_update_low: {type: number, minimum: 0, maximum: 1, default: 0.8}
      template_update_high: {type: number, minimum: 0, maximum: 1, default: 0.95}
      lk_model: {type: string, enum: [affine, similarity, scale, translation], default: affine, description: "warp of the sub-pixel Lucas-Kanade alignment of the key-frame template: affine (the marker may change size and perspective), similarity (rotation and uniform scale), scale (per-axis scale, no rotation) or translation only (e.g. a ball whose pattern turns)"}
      lk_plane: {type: boolean, default: true, description: "with a homography calibration, run the alignment in the calibration plane (a flat marker parallel to it), where the view's perspective is exact; false aligns in the image (an affine warp there leaves ~0.1 px on oblique views)"}
      template_scale: {type: number, minimum: 1, maximum: 4, default: 1.6, description: template half-size in marker radii}
      subpixel: {type: string, enum: [lk, quadratic, gaussian, centroid], default: lk, description: "sub-pixel refinement: Lucas-Kanade alignment of the key-frame template, quadratic or Gaussian peak fit on the score map, or the marker's contrast centroid"}
      lk_iterations: {type: integer, minimum: 1, maximum: 100, default: 12, description: maximum Lucas-Kanade iterations per frame}
      lk_max_shift_px: {type: number, exclusiveMinimum: 0, maximum: 100, default: 1.5, description: the LK result is rejected when it lies further than this from the peak fit}
      progress_min_frames: {type: integer, minimum: 1, maximum: 1000000000, default: 300, description: videos with at least this many frames draw a progress bar on stderr}
      min_template_contrast: {type: number, minimum: 0, maximum: 255, default: 8.0, description: grey-level standard deviation (0-255) the key-frame patch around marker.center_px must reach; below it the click is refused as featureless}
      jump_gate_radii: {type: number, exclusiveMinimum: 0, maximum: 1000, default: 1.5, description: "motion gate: a match further than this many marker radii from the prediction is lost unless it reaches far_match_score"}
      jump_gate_growth_radii: {type: number, minimum: 0, maximum: 1000, default: 0.5, description: the motion gate grows by this many marker radii per frame since the marker was last found}
      far_match_score: {type: number, minimum: 0, maximum: 1, default: 0.95, description: score a match beyond the motion gate needs to be accepted}
      snap_start: {type: boolean, default: false, description: "with centre: click, move the click (marker.center_px) to the marker's centre of point symmetry before tracking"}
      centre: {type: string, enum: [mark, click], default: mark, description: "what the track follows: mark = the centre of the round mark, found from the click in the key frame and in every frame (the click only seeds the search); click = exactly the clicked point, as Tracker does"}
      search_speed_frac: {type: number, minimum: 0, maximum: 10, default: 0.75, description: "fast targets: the search window's half-size is at least this fraction of the predicted motion per frame"}
      gate_speed_frac: {type: number, minimum: 0, maximum: 10, default: 0.75, description: "the motion gate widens by this fraction of the predicted motion per frame (per frame since the last found one)"}
      moving_radii: {type: number, exclusiveMinimum: 0, maximum: 1000, default: 1.0, description: "the target counts as moving (stop and background tests apply, the turn of its motion is measured) from this many marker radii per frame"}
      stop_fraction: {type: number, minimum: 0, maximum: 1, default: 0.25, description: "stop test: a match that moved less than this fraction of the predicted motion while the target was moving is lost (stopped)"}
      background_score: {type: number, minimum: 0, maximum: 1, default: 0.9, description: "background test: a match whose patch correlates this much with the same place in the previous frame, where the target was not, is lost (background)"}
      appearance_score: {type: number, minimum: -1, maximum: 1, default: 0.4, description: "appearance test: the key template, warped to the aligned shape, must correlate at least this much with the match (else lost: appearance)"}
      motion_memory_frames: {type: integer, minimum: 1, maximum: 1000000, default: 5, description: "after this many frames without a found one the motion is forgotten: the whole frame is searched, without motion-based tests"}
      candidates: {type: integer, minimum: 1, maximum: 50, default: 5, description: "peaks of the search window tested in turn by the lost-target tests"}
      redetect_candidates: {type: integer, minimum: 1, maximum: 50, default: 8, description: "peaks tested in the wide searches (first frame after the key frame, whole-frame re-detection)"}
      ambiguity_margin: {type: number, minimum: 0, maximum: 1, default: 0.05, description: "candidates scoring within this of the best are near-equals (look-alikes); the one nearest the prediction is taken"}
      ambiguity_ratio: {type: number, minimum: 0, maximum: 1, default: 0.5, description: "near-equal look-alikes make the frame lost (ambiguous) unless the nearest is closer than this fraction of the next one's distance to the prediction"}
      motion_weight: {type: number, minimum: 0, maximum: 10, default: 0.5, description: "within the motion gate a candidate's score counts less by this times its squared distance from the prediction in gate units"}
  trajectory:
    type: object
    additionalProperties: false
    properties:
      savgol_window_s: {type: number, exclusiveMinimum: 0, maximum: 60, default: 0.25}
      savgol_polyorder: {type: integer, minimum: 1, maximum: 5, default: 3}
      max_gap_s: {type: number, exclusiveMinimum: 0, maximum: 3600, default: 0.2, description: "gaps of lost frames longer than this split the trajectory into separately smoothed segments (shorter ones are bridged for the filter only)"}
  sync:
    type: object
    additionalProperties: false
    properties:
      max_offset_s: {type: number, exclusiveMinimum: 0, maximum: 86400, default: 10.0, description: "the offset is searched within +- this of the offset aligning the starts of video and log"}
      motion_threshold_mps: {type: number, exclusiveMinimum: 0, maximum: 10, default: 0.03, description: speeds below this count as rest; both signals must exceed it}
      min_correlation: {type: number, minimum: 0, maximum: 1, default: 0.5, description: weakest coarse normalised cross-correlation accepted as a match}
      coarse_step_s: {type: number, minimum: 0.0001, maximum: 10, default: 0.01, description: "grid step of the coarse cross-correlation; 2 max_offset_s / coarse_step_s grid points, at most 2 000 000"}
      refine_range_s: {type: number, exclusiveMinimum: 0, maximum: 5, default: 0.1, description: half-width of the fine least-squares scan around the coarse offset}
      onset_reach_wheels_m: {type: number, exclusiveMinimum: 0, maximum: 100, default: 0.01, description: "start-of-motion fit of the commanded displacement uses the samples until it is this far from rest, m"}
      onset_max_rise_s: {type: number, minimum: 0, maximum: 10, default: 0.08, description: "start-of-motion fit of the wheels: the time over which their acceleration builds up (motor speed controller) is fitted within [0, this], s"}
      onset_reach_body_m: {type: number, exclusiveMinimum: 0, maximum: 100, default: 0.04, description: "start-of-motion fit of the tracked marker uses the frames until it is this far from rest, m"}
      edge_tolerance_s: {type: number, exclusiveMinimum: 0, maximum: 60, default: 0.04, description: "slip-model fit and start-of-motion match further apart than this: the slip model cannot explain the start (spin-up) and the start-of-motion match is used"}
  slip:
    type: object
    additionalProperties: false
    properties:
      rest_speed_mps: {type: number, exclusiveMinimum: 0, maximum: 10, default: 0.02, description: "both speeds below this: rest, slip ratio 0"}
      cruise_accel_mps2: {type: number, exclusiveMinimum: 0, maximum: 100, default: 0.08, description: "|d|v_cmd|/dt| below this while moving: cruise; above: accelerate / brake"}
      min_phase_s: {type: number, minimum: 0, maximum: 3600, default: 0.2, description: phase segments shorter than this are merged into a neighbour}
      accel_window_s: {type: number, exclusiveMinimum: 0, maximum: 60, default: 0.2, description: window of the local quadratic fit giving d|v_cmd|/dt}
      track_accel_window_s: {type: number, exclusiveMinimum: 0, maximum: 60, default: 0.5, description: "window of the local quadratic fit giving dv_track/dt; cruise needs |dv_track/dt| below cruise_accel_mps2 too"}
  checks:
    type: object
    additionalProperties: false
    default: {}
    description: thresholds of the named checks written into the stage JSONs (docs/formats.md, Checks)
    properties:
      max_lost_run_s: {type: number, exclusiveMinimum: 0, maximum: 3600, default: 0.5, description: "the marker lost for longer than this in one run (s): check marker_lost_run"}
      max_lost_fraction: {type: number, minimum: 0, maximum: 1, default: 0.2, description: "lost in more than this fraction of the frames: check marker_lost_fraction"}
      jump_radii: {type: number, exclusiveMinimum: 0, maximum: 1000, default: 2.0, description: "a step between visible frames above this many marker radii per frame: check marker_jump"}
      calibration_residual_px: {type: number, exclusiveMinimum: 0, maximum: 10000, default: 2.0, description: "RMS residual of the calibration points above this (px): check calibration_residual"}
      speed_margin: {type: number, minimum: 0, maximum: 100, default: 0.25, description: "tracked speed above the robot's max_speed_mps by more than this fraction: check speed_beyond_limit"}
      accel_margin: {type: number, minimum: 0, maximum: 100, default: 0.5, description: "tracked acceleration above max_accel_mps2 by more than this fraction: check acceleration_beyond_limit"}
      static_fraction: {type: number, minimum: 0, maximum: 1, default: 0.2, description: "tracked path shorter than this fraction of the wheels' distance: check marker_static"}
      sync_uncertainty_s: {type: number, exclusiveMinimum: 0, maximum: 3600, default: 0.05, description: "sync uncertainty above this (s): check sync_uncertain"}
      cruise_slip: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.1, description: "|mean cruise slip ratio| above this (with the two below): check cruise_slip_constant"}
      cruise_slip_spread: {type: number, exclusiveMinimum: 0, maximum: 100, default: 0.5, description: "the cruise slip's standard deviation below this fraction of its mean: constant"}
      speed_gain_tolerance: {type: number, exclusiveMinimum: 0, maximum: 100, default: 0.1, description: "|cruise speed gain (v_track / v_cmd) - 1| above this"}
      envelope_margin: {type: number, minimum: 0, maximum: 100, default: 0.1, description: "a predicted drive's speed, acceleration, yaw rate, turn tightness or lateral acceleration from the wheels above its training drives' maximum by more than this fraction: check prediction_outside_training"}
  fit:
    type: object
    additionalProperties: false
    properties:
      knots_per_phase: {type: integer, minimum: 1, maximum: 100, default: 2}
      fit_rolling_resistance: {type: boolean, default: false}
      max_nfev: {type: integer, minimum: 1, maximum: 1000000, default: 400}
      yaw_rate_weight_m: {type: number, minimum: 0, maximum: 100, default: 0.18, description: length (m) scaling the yaw-rate residual to a speed residual}
      yaw_min_speed_mps: {type: number, minimum: 0, maximum: 10, default: 0.05, description: tracked speed above which the course rate enters the fit}
      heading_distance_m: {type: number, exclusiveMinimum: 0, maximum: 100, default: 0.10, description: initial heading from the direction to the first sample this far from the start}
      sides: {enum: [auto, symmetric, independent], default: auto, description: one torque course for both sides or one per side (auto - per side when the course turns)}
      turn_min_rad: {type: number, minimum: 0, maximum: 1000, default: 0.1, description: 5-95 % range of the course angle above which auto fits each side}
  model:
    type: object
    additionalProperties: false
    properties:
      rk4_step_s: {type: number, minimum: 0.00001, maximum: 0.1, default: 0.001, description: fixed step of the classical Runge-Kutta 4 integrator, s}
      sign_smoothing_mps: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.001, description: "lower bound of the velocity band of the stick-slip sign() in Coulomb friction; raised automatically so that friction cannot reverse a velocity within one RK4 step (fit.json reports the value used as sign_smoothing_effective_mps)"}
  prediction:
    type: object
    additionalProperties: false
    default: {}
    description: models fitted across the drives of one robot/surface and the prediction of each drive from the others
    properties:
      heading_distance_m: {type: number, exclusiveMinimum: 0, maximum: 10, default: 0.10, description: "initial heading of a prediction: the predicted and the tracked direction from the start agree at the first sample this far away"}
      max_nfev: {type: integer, minimum: 1, maximum: 100000, default: 200, description: evaluations of a joint fit (at most)}
      max_folds: {type: integer, minimum: 2, maximum: 100000, default: 8, description: "prediction folds of a robot/surface: up to this many drives each is predicted from all the others (leave one out); beyond it, drive i of the sorted ids is in fold i mod max_folds and predicted from the other folds (k-fold): a surface costs min(n, max_folds) fits"}
      max_training_drives: {type: integer, minimum: 0, maximum: 100000, default: 16, description: "a prediction fold is fitted on at most this many of its training drives, spread evenly over them in sorted order (chosen by the ids alone): a study's folds stop growing with its drives; 0: no limit. The robot/surface's own fit (study/surfaces.json) uses all its drives"}
      slip_max_step_s: {type: number, minimum: 0.00001, maximum: 0.1, default: 0.005, description: "slip model: largest RK4 step, s; the step shrinks further where the tyres are stiff (h times the stiffness bound <= 2.5)"}
      slip_speed_floor_mps: {type: number, exclusiveMinimum: 0, maximum: 10, default: 0.01, description: "slip model: floor of the reference speed dividing the slips (regularises rest; larger = softer tyre at low speed; the RK4 step shrinks where the tyres are stiff)"}
