# Orientation availability (autoware_perception_msgs):
# UNAVAILABLE: only the position is known; SIGN_UNKNOWN: heading known up to a sign
# flip; AVAILABLE: the full orientation is known.
uint8 UNAVAILABLE=0
uint8 SIGN_UNKNOWN=1
uint8 AVAILABLE=2

geometry_msgs/PoseWithCovariance pose_with_covariance
bool has_position_covariance
uint8 orientation_availability

geometry_msgs/TwistWithCovariance twist_with_covariance
bool has_twist
bool has_twist_covariance
