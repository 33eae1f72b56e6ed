# visualization_msgs/msg/MarkerArray: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
visualization_msgs/Marker[] markers
