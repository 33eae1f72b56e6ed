# The 9 keypoints of one detected agent (silm_msgs).
#
# Link to the detection: detection_index is the index into the `objects` array
# (autoware DetectedObjects) or `detections` array (vision_msgs Detection3DArray)
# of THE detections message on KeypointsArray.detections_topic whose header stamp
# equals KeypointsArray.header.stamp. The pair (stamp, index) names exactly one
# detection.
#
# Point layout per class: see tracking/keypoints.py (pedestrian body points,
# vehicle box corners and wheels, cyclist handlebar/pedals/wheels/head).

uint32 detection_index
# tracking.AgentClass value: 0 unknown, 1 vehicle, 2 pedestrian, 3 cyclist.
uint8 category
# 9 points in the KeypointsArray header frame (metres).
geometry_msgs/Point[] points
# 9 confidences in [0, 1]; 0 marks a point that was not seen.
float32[] confidence
# True when the points are geometric proxies computed from the box, not observed.
bool derived
