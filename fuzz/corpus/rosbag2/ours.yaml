rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  duration:
    nanoseconds: 240000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 59
  topics_with_message_count:
  - topic_metadata:
      name: /ground_truth
      type: nav_msgs/msg/Odometry
      serialization_format: cdr
      offered_qos_profiles: |
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false
    message_count: 20
  - topic_metadata:
      name: /map
      type: nav_msgs/msg/OccupancyGrid
      serialization_format: cdr
      offered_qos_profiles: |
        - history: 1
          depth: 1
          reliability: 1
          durability: 1
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false
    message_count: 1
  - topic_metadata:
      name: /odom
      type: nav_msgs/msg/Odometry
      serialization_format: cdr
      offered_qos_profiles: |
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false
    message_count: 13
  - topic_metadata:
      name: /scan
      type: sensor_msgs/msg/LaserScan
      serialization_format: cdr
      offered_qos_profiles: |
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false
    message_count: 10
  - topic_metadata:
      name: /tf
      type: tf2_msgs/msg/TFMessage
      serialization_format: cdr
      offered_qos_profiles: |
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false
    message_count: 13
  - topic_metadata:
      name: /tf_static
      type: tf2_msgs/msg/TFMessage
      serialization_format: cdr
      offered_qos_profiles: |
        - history: 1
          depth: 1
          reliability: 1
          durability: 1
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false
    message_count: 1
  - topic_metadata:
      name: /world
      type: visualization_msgs/msg/MarkerArray
      serialization_format: cdr
      offered_qos_profiles: |
        - history: 1
          depth: 1
          reliability: 1
          durability: 1
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false
    message_count: 1
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - bag_0.mcap
  files:
  - path: bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
    duration:
      nanoseconds: 240000000
    message_count: 59
