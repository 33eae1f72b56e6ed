# tf2_msgs/msg/TFMessage: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
geometry_msgs/TransformStamped[] transforms
