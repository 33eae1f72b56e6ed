# Prediction metrics of one agent at one prediction time (silm_msgs).
# Same object_id as the agent's PredictedObject.
# 16-byte UUID, as unique_identifier_msgs/UUID in ROS 2.
uint8[16] object_id
uint32 track_id
# tracking.AgentClass value.
uint8 agent_class
float32 min_ade_m
float32 min_fde_m
bool miss
# Its future (ground truth or smoothed track) moves >= 1 m over the horizon.
bool moving
