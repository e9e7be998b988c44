rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 9931752202
  files:
  - duration:
      nanoseconds: 9931752202
    message_count: 5473
    path: 8.0_driver.mcap
    starting_time:
      nanoseconds_since_epoch: 1696152600216746636
  message_count: 5473
  relative_file_paths:
  - 8.0_driver.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1696152600216746636
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 991
    topic_metadata:
      name: /vehicle/imu_lower/data
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 996
    topic_metadata:
      name: /ntv/sim/truth
      offered_qos_profiles: []
      serialization_format: cdr
      type: ntv_msgs/msg/VehicleTruth
      type_description_hash: 
        RIHS01_e5cfae6aff1cbc09e6a05d22af4b4e051fbce98f237161dadd7767e502f03575
  - message_count: 498
    topic_metadata:
      name: /vehicle/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 996
    topic_metadata:
      name: /vehicle/lean_pot
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 996
    topic_metadata:
      name: /vehicle/steering_angle
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 996
    topic_metadata:
      name: /vehicle/imu_upper/data
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  version: 9
