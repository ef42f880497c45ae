# One observation of the controlled system, as published by a simulator (clean) or by the
# attacker node (perturbed). The agent answers each Observation with exactly one Action.
std_msgs/Header header   # stamp: when the observation was taken; frame_id: the environment id
uint64 episode           # episode counter of the publishing simulator, starting at 0
uint32 step              # step index inside the episode, 0 right after reset
float64[] data           # flattened observation vector (length fixed per environment)
