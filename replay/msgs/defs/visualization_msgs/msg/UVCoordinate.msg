# visualization_msgs/msg/UVCoordinate: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
float32 u
float32 v
