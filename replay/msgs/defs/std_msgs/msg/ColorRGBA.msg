# std_msgs/msg/ColorRGBA: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
float32 r
float32 g
float32 b
float32 a
