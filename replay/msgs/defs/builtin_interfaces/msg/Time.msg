# builtin_interfaces/msg/Time: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
int32 sec
uint32 nanosec
