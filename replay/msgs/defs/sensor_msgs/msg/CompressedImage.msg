# sensor_msgs/msg/CompressedImage: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
std_msgs/Header header
string format
uint8[] data
