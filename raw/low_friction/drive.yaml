robot: leo_rover
description: 'synthetic: low friction (mu 0.2), abrupt start and stop: wheel spin-up
  and sliding; wrapping 16-bit encoder counters'
calibration:
  image_points:
  - [97.81, 292.76]
  - [261.37, 294.85]
  - [426.16, 296.08]
  - [135.37, 238.01]
  - [272.31, 239.04]
  - [410.24, 240.45]
  - [45.48, 197.62]
  - [162.31, 198.3]
  - [279.84, 198.83]
  - [398.25, 199.97]
  world_points:
  - [0.6249, -0.6]
  - [1.5399, -0.6]
  - [2.4548, -0.6]
  - [0.6249, -0.0]
  - [1.5399, -0.0]
  - [2.4548, -0.0]
  - [-0.29, 0.6]
  - [0.6249, 0.6]
  - [1.5399, 0.6]
  - [2.4548, 0.6]
marker:
  frame: 0
  center_px: [36.5, 237.1]
  radius_px: 7.5
sync: {offset_s: null}
encoder: {ticks_per_rev: 16384, counter_bits: 16}
