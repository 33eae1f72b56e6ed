# unique_identifier_msgs/msg/UUID: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
uint8[16] uuid
