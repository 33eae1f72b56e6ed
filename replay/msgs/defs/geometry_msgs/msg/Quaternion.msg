# geometry_msgs/msg/Quaternion: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
float64 x
float64 y
float64 z
float64 w
