# geometry_msgs/msg/TransformStamped: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
std_msgs/Header header
string child_frame_id
geometry_msgs/Transform transform
