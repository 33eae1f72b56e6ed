# std_msgs/msg/Header: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
builtin_interfaces/Time stamp
string frame_id
