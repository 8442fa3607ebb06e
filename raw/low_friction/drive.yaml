robot: leo_rover
description: 'synthetic: very low friction (mu 0.045), abrupt start: strong wheel
  spin-up, then sliding at the stop; wrapping 16-bit encoder counters'
surface: wet_ice
calibration:
  image_points:
  - [107.31, 293.1]
  - [278.26, 294.07]
  - [452.29, 295.8]
  - [142.69, 238.5]
  - [287.43, 240.05]
  - [431.73, 240.43]
  - [44.61, 197.62]
  - [169.08, 197.74]
  - [292.36, 198.62]
  - [417.71, 200.75]
  world_points:
  - [0.6737, -0.6]
  - [1.6374, -0.6]
  - [2.6011, -0.6]
  - [0.6737, 0.0]
  - [1.6374, 0.0]
  - [2.6011, 0.0]
  - [-0.29, 0.6]
  - [0.6737, 0.6]
  - [1.6374, 0.6]
  - [2.6011, 0.6]
marker:
  frame: 0
  center_px: [37.2, 236.3]
  radius_px: 7.5
  body_xy_m: [-0.032, 0.001]
sync: {offset_s: null}
encoder: {ticks_per_rev: 16384, counter_bits: 16}
