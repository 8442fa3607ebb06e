robot: leo_rover
description: 'synthetic: very low friction (mu 0.045), abrupt start: strong wheel
  spin-up, then sliding at the stop; wrapping 16-bit encoder counters'
calibration:
  image_points:
  - [106.48, 292.85]
  - [278.89, 295.03]
  - [452.71, 296.35]
  - [142.63, 238.07]
  - [286.97, 239.17]
  - [432.42, 240.64]
  - [45.48, 197.62]
  - [168.57, 198.34]
  - [292.45, 198.92]
  - [417.3, 200.11]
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
  center_px: [36.5, 237.1]
  radius_px: 7.5
sync: {offset_s: null}
encoder: {ticks_per_rev: 16384, counter_bits: 16}
