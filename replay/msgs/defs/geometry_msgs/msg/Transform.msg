# geometry_msgs/msg/Transform: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/Vector3 translation
geometry_msgs/Quaternion rotation
