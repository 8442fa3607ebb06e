robot: leo_rover
description: 'synthetic: the paper''s straight run (Table 1 parameters, peak ~0.4
  m/s, 9.141 s of commanded motion) on a laminate floor'
calibration:
  image_points:
  - [186.7, 298.64]
  - [416.23, 301.27]
  - [23.44, 240.0]
  - [211.13, 241.79]
  - [400.85, 243.19]
  - [593.33, 244.53]
  - [68.23, 199.99]
  - [228.35, 201.08]
  - [390.63, 202.36]
  - [553.9, 203.46]
  world_points:
  - [1.0664, -0.6]
  - [2.2727, -0.6]
  - [-0.14, 0.0]
  - [1.0664, 0.0]
  - [2.2727, 0.0]
  - [3.4791, 0.0]
  - [-0.14, 0.6]
  - [1.0664, 0.6]
  - [2.2727, 0.6]
  - [3.4791, 0.6]
marker:
  frame: 0
  center_px: [62.3, 240.3]
  radius_px: 7.7
sync: {offset_s: null}
