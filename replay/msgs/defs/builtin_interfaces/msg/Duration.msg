# builtin_interfaces/msg/Duration: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
int32 sec
uint32 nanosec
