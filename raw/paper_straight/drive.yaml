robot: leo_rover
description: 'synthetic: the paper''s straight run (Table 1 torque limit, peak ~0.4
  m/s, 9.141 s of commanded motion): abrupt start with wheel spin-up on a slippery
  floor, body ahead while braking'
surface: slippery_floor
calibration:
  image_points:
  - [193.18, 298.07]
  - [431.26, 301.29]
  - [24.27, 239.69]
  - [217.46, 241.07]
  - [413.51, 243.88]
  - [611.65, 245.52]
  - [68.91, 200.42]
  - [234.43, 200.84]
  - [400.37, 203.33]
  - [568.93, 204.23]
  world_points:
  - [1.1041, -0.6]
  - [2.3481, -0.6]
  - [-0.14, 0.0]
  - [1.1041, 0.0]
  - [2.3481, 0.0]
  - [3.5922, 0.0]
  - [-0.14, 0.6]
  - [1.1041, 0.6]
  - [2.3481, 0.6]
  - [3.5922, 0.6]
marker:
  frame: 0
  center_px: [62.4, 241.0]
  radius_px: 7.7
  body_xy_m: [-0.038, -0.001]
sync: {offset_s: null}
