# vision_msgs (ROS 1 Noetic): integer class id, score and pose.
int64 id
float64 score
geometry_msgs/PoseWithCovariance pose
