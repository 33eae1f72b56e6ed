std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox3D bbox
# Tracking id across messages, if any (empty for raw detections).
string id
