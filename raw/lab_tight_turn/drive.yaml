robot: leo_rover
description: 'synthetic: lab floor, forward, tight left turn then tight right turn,
  the inner side backing slowly (-0.06 / +0.32 m/s)'
surface: lab_floor
calibration:
  image_points:
  - [18.82, 163.03]
  - [85.62, 163.33]
  - [150.18, 163.8]
  - [217.56, 164.51]
  - [50.65, 108.51]
  - [102.92, 108.72]
  - [152.56, 108.25]
  - [204.37, 108.38]
  - [71.76, 75.34]
  - [112.87, 73.78]
  - [153.45, 74.91]
  - [194.91, 75.18]
  world_points:
  - [-0.4009, -0.553]
  - [-0.0009, -0.553]
  - [0.3991, -0.553]
  - [0.7991, -0.553]
  - [-0.4009, 0.047]
  - [-0.0009, 0.047]
  - [0.3991, 0.047]
  - [0.7991, 0.047]
  - [-0.4009, 0.647]
  - [-0.0009, 0.647]
  - [0.3991, 0.647]
  - [0.7991, 0.647]
marker:
  frame: 0
  center_px: [96.0, 111.4]
  radius_px: 6.3
  body_xy_m: [-0.038, 0.001]
sync: {offset_s: null}
encoder: {ticks_per_rev: 16384, counter_bits: 16}
