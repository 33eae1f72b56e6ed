# geometry_msgs/msg/AccelWithCovariance: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/Accel accel
float64[36] covariance
