# Scores of the predictions made at one time against the ground truth (silm_msgs).
# header.stamp = the prediction time; header.frame_id = the frame of the scored positions.
Header header
duration horizon
uint8 num_modes
float32 miss_threshold_m
# Agents predicted at this time (scored or not).
uint32 predicted
# All scored agents but UNKNOWN ones (they have a per_class row of their own).
ClassMetrics overall
ClassMetrics[] per_class
AgentMetrics[] agents
# The same over the moving agents only (future moves >= 1 m over the horizon).
ClassMetrics overall_moving
ClassMetrics[] per_class_moving
