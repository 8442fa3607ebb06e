robot: leo_rover
description: 'synthetic: the paper''s straight run (Table 1 torque limit, peak ~0.4
  m/s, 9.141 s of commanded motion): abrupt start with wheel spin-up on a slippery
  floor, body ahead while braking'
calibration:
  image_points:
  - [193.82, 298.71]
  - [430.68, 301.42]
  - [23.44, 240.0]
  - [217.04, 241.84]
  - [412.79, 243.29]
  - [611.46, 244.69]
  - [68.23, 199.99]
  - [233.39, 201.12]
  - [400.81, 202.43]
  - [569.32, 203.57]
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
  center_px: [62.3, 240.3]
  radius_px: 7.7
sync: {offset_s: null}
