# geometry_msgs/msg/Polygon: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/Point32[] points
