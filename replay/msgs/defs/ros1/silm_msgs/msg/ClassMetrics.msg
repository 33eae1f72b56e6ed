# Prediction metrics of one agent class at one prediction time (silm_msgs).
uint8 ALL_CLASSES=255
# tracking.AgentClass value; 255 (ALL_CLASSES) = all classes together.
uint8 agent_class
# Agents scored (with a full ground-truth future).
uint32 scored
# Means over scored agents; L2 distances in metres (Protocol A definitions).
float32 min_ade_m
float32 min_fde_m
# Fraction of scored agents with minFDE above the miss threshold.
float32 miss_rate
