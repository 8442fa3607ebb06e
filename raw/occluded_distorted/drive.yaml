robot: leo_rover
description: 'synthetic: straight diagonal run behind a pole that hides the marker;
  wide-angle lens with barrel distortion'
surface: lab_floor
calibration:
  image_points:
  - [86.61, 317.58]
  - [207.61, 303.22]
  - [332.14, 281.44]
  - [434.7, 262.48]
  - [105.9, 273.55]
  - [206.76, 260.35]
  - [308.67, 245.56]
  - [399.53, 232.01]
  - [122.02, 243.31]
  - [207.47, 230.28]
  - [294.42, 220.12]
  - [371.2, 210.89]
  world_points:
  - [-0.4888, -0.436]
  - [0.3931, -0.436]
  - [1.275, -0.436]
  - [2.1569, -0.436]
  - [-0.4888, 0.164]
  - [0.3931, 0.164]
  - [1.275, 0.164]
  - [2.1569, 0.164]
  - [-0.4888, 0.764]
  - [0.3931, 0.764]
  - [1.275, 0.764]
  - [2.1569, 0.764]
  camera_matrix:
  - [331.3697, 0.0, 319.5]
  - [0.0, 331.3697, 239.5]
  - [0.0, 0.0, 1.0]
  dist_coeffs: [-0.28, 0.09, 0.0, 0.0, 0.0]
marker:
  frame: 0
  center_px: [127.1, 288.1]
  radius_px: 5.9
  body_xy_m: [-0.038, 0.005]
sync: {offset_s: null}
