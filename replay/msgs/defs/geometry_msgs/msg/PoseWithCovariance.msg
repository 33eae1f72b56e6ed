# geometry_msgs/msg/PoseWithCovariance: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/Pose pose
float64[36] covariance
