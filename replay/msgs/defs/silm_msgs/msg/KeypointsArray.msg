# Keypoints of the agents of one detections message (silm_msgs).
# header.stamp equals the stamp of that detections message and header.frame_id its frame.
std_msgs/Header header
# Topic of the detections message the agents index into.
string detections_topic
AgentKeypoints[] agents
