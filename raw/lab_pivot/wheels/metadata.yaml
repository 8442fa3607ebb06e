rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 5600000000
  files:
  - duration:
      nanoseconds: 5600000000
    message_count: 113
    path: wheels.db3
    starting_time:
      nanoseconds_since_epoch: 3305000000000
  message_count: 113
  relative_file_paths:
  - wheels.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 3305000000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 113
    topic_metadata:
      name: /firmware/wheel_states
      offered_qos_profiles: ''
      serialization_format: cdr
      type: leo_msgs/msg/WheelStates
      type_description_hash: 
        RIHS01_0f0d021d0893a05dc7a0688543ec38ac785c35e6d5d0b42fff84bd2b41ef1c27
  version: 8
