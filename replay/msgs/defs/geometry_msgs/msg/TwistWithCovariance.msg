# geometry_msgs/msg/TwistWithCovariance: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/Twist twist
float64[36] covariance
