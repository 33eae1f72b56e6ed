# geometry_msgs/msg/Point32: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
float32 x
float32 y
float32 z
