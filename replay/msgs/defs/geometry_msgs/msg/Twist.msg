# geometry_msgs/msg/Twist: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular
