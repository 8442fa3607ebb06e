$schema: "https://json-schema.org/draft/2020-12/schema"
title: metadata of one test drive (raw_dir/<drive_id>/drive.yaml), SPEC section 2
type: object
additionalProperties: false
# calibration and marker are required with a video, refused without one (pipeline.drives)
required: [robot]
$defs:
  point2: {type: array, items: {type: number, minimum: -100000, maximum: 100000}, minItems: 2, maxItems: 2}
  aruco_dictionary:
    type: string
    enum: [DICT_4X4_50, DICT_4X4_100, DICT_4X4_250, DICT_4X4_1000, DICT_5X5_50, DICT_5X5_100, DICT_5X5_250,
           DICT_5X5_1000, DICT_6X6_50, DICT_6X6_100, DICT_6X6_250, DICT_6X6_1000, DICT_7X7_50, DICT_7X7_100,
           DICT_7X7_250, DICT_7X7_1000, DICT_ARUCO_ORIGINAL, DICT_ARUCO_MIP_36H12, DICT_APRILTAG_16H5,
           DICT_APRILTAG_25H9, DICT_APRILTAG_36H10, DICT_APRILTAG_36H11]
    description: OpenCV's predefined ArUco dictionary (cv2.aruco)
if: {properties: {calibration: {required: [aruco]}}, required: [calibration]}
then: {properties: {marker: {required: [height_m]}}}
properties:
  robot: {type: string, minLength: 1, description: a key of `robots:` in config/config.yaml}
  description: {type: string, description: free text}
  surface:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_-]*$"
    default: default
    description: "the floor the drive is on (letters, digits, '_', '-'); drives of one robot and surface share the floor's and tyres' parameters (study/odometry.json, study/surfaces.json); default: default"
  video:
    type: object
    additionalProperties: false
    properties:
      fps: {type: number, exclusiveMinimum: 0, maximum: 100000, description: "frame rate overriding the container timestamps; required with a video/ image sequence"}
  calibration:
    type: object
    additionalProperties: false
    if: {required: [aruco]}
    then: {}
    else: {required: [image_points, world_points]}
    properties:
      aruco:
        type: object
        additionalProperties: false
        required: [dictionary, size_m, tags]
        description: "ArUco tags lying on the floor at known positions replace image_points/world_points (needs marker.height_m)"
        properties:
          dictionary: {$ref: "#/$defs/aruco_dictionary"}
          size_m: {type: number, exclusiveMinimum: 0, maximum: 100, description: "side of each tag's black square, m"}
          tags:
            type: object
            minProperties: 2
            additionalProperties: {$ref: "#/$defs/point2"}
            description: "tag id -> [x, y], the tag's centre on the floor, m (the calibration's world frame)"
          frame: {type: integer, minimum: 0, maximum: 10000000, default: 0, description: the frame the floor tags are detected in}
      image_points: {type: array, items: {$ref: "#/$defs/point2"}, minItems: 2, description: "pixels [u, v]; 2 = scale stick, >= 4 = homography"}
      world_points: {type: array, items: {$ref: "#/$defs/point2"}, minItems: 2, description: "metres [x, y] in the marker's plane, same order"}
      camera_matrix:
        type: array
        minItems: 3
        maxItems: 3
        items: {type: array, items: {type: number, minimum: -1000000, maximum: 1000000}, minItems: 3, maxItems: 3}
        description: 3x3 pinhole camera matrix; with dist_coeffs, the track is undistorted first
      dist_coeffs: {type: array, items: {type: number, minimum: -10000, maximum: 10000}, minItems: 4, maxItems: 8, description: "OpenCV distortion coefficients k1 k2 p1 p2 (k3 ...)"}
  marker:
    type: object
    additionalProperties: false
    if: {required: [aruco]}
    then: {}
    else: {required: [frame, center_px, radius_px]}
    properties:
      aruco:
        type: object
        additionalProperties: false
        required: [dictionary, id, size_m]
        description: "an ArUco tag on the robot replaces frame/center_px/radius_px: its centre is the tracked point, its x-axis gives the heading"
        properties:
          dictionary: {$ref: "#/$defs/aruco_dictionary"}
          id: {type: integer, minimum: 0, maximum: 100000, description: the tag's id in the dictionary}
          size_m: {type: number, exclusiveMinimum: 0, maximum: 100, description: "side of the tag's black square, m"}
          yaw_offset_rad: {type: number, minimum: -7, maximum: 7, default: 0.0, description: "angle from the tag's x-axis to the robot's forward axis, rad"}
      height_m: {type: number, minimum: 0, maximum: 100, description: "height of the marker's plane above the floor, m (required with calibration.aruco)"}
      frame: {type: integer, minimum: 0, maximum: 10000000, description: frame index where the marker is identified}
      center_px: {$ref: "#/$defs/point2", description: "marker centre [u, v] in that frame"}
      radius_px: {type: number, exclusiveMinimum: 0, maximum: 5000, description: approximate marker radius}
      body_xy_m:
        type: array
        items: {type: number, minimum: -10, maximum: 10}
        minItems: 2
        maxItems: 2
        description: "the tracked point's place on the body [x, y], m, tape-measured from the robot's geometric centre (midway between the front and rear axles and between the left and right wheels; x forward, y left): a prior on the place the cross-drive fits find"
      body_xy_uncertainty_m: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.005, description: "standard deviation of each coordinate of marker.body_xy_m, m (default a tape measure's 5 mm)"}
  motion:
    type: object
    additionalProperties: false
    description: "measured motion from motion capture: a pose topic in the drive's bag (or motion.csv in the drive folder)"
    properties:
      topic: {type: string, minLength: 1, maxLength: 500, description: "pose topic in wheels.bag / wheels.mcap / wheels/ (geometry_msgs/msg/PoseStamped, geometry_msgs/msg/TransformStamped, nav_msgs/msg/Odometry)"}
      point_m: {$ref: "#/$defs/point2", description: "the tracked point [x, y] in the body frame of the pose (m); default its origin"}
  wheels:
    type: object
    additionalProperties: false
    description: which messages of a ROS bag are the wheel states; default the LEO Rover firmware's /firmware/wheel_states
    properties:
      topic: {type: string, minLength: 1, description: "topic of leo_msgs/msg/WheelStates or sensor_msgs/msg/JointState messages"}
      joints:
        type: object
        additionalProperties: false
        required: [FL, FR, RL, RR]
        description: JointState joint name of each wheel; default recognised by name (wheel_FL_joint, front_left, ...)
        properties:
          FL: {type: string, minLength: 1}
          FR: {type: string, minLength: 1}
          RL: {type: string, minLength: 1}
          RR: {type: string, minLength: 1}
      position: {type: string, enum: [rad, ticks], default: rad, description: "JointState position unit: rad, or cumulative encoder ticks (needs encoder.ticks_per_rev)"}
  encoder:
    type: object
    additionalProperties: false
    required: [ticks_per_rev]
    properties:
      ticks_per_rev: {type: number, exclusiveMinimum: 0, maximum: 1000000000}
      counter_bits: {type: integer, minimum: 2, maximum: 64}
  sync:
    type: object
    additionalProperties: false
    properties:
      offset_s: {type: [number, "null"], minimum: -86400, maximum: 86400, default: null, description: "t_log = t_video + offset_s; null = estimate from the data"}
