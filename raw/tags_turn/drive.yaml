robot: leo_rover
description: 'synthetic: left turn (about 75 degrees) with an ArUco tag on the robot
  (heading measured) and four on the floor'
surface: lab_floor
calibration:
  aruco:
    dictionary: DICT_4X4_50
    size_m: 0.15
    tags:
      3: [-0.15, -0.45]
      4: [1.25, -0.45]
      5: [1.25, 0.85]
      6: [-0.15, 0.85]
marker:
  aruco: {dictionary: DICT_4X4_50, id: 7, size_m: 0.14, yaw_offset_rad: -1.5707963267948966}
  height_m: 0.18
  body_xy_m: [-0.027, 0.001]
sync: {offset_s: null}
