# geometry_msgs/msg/Pose: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
