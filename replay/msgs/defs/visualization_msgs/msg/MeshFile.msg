# visualization_msgs/msg/MeshFile: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
string filename
uint8[] data
