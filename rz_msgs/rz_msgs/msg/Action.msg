# The agent's answer to one Observation. Hybrid action spaces use both vectors; a Box space
# leaves `discrete` empty, a Discrete space leaves `continuous` empty.
uint8 SOURCE_SEARCH=0            # chosen by the full sampled MCTS within its deadline
uint8 SOURCE_HOLD_LAST=1         # fallback: the previous action repeated
uint8 SOURCE_ZERO=2              # fallback: the zero / first action
uint8 SOURCE_POLICY_HEAD=3       # fallback: the prediction network's policy without search

std_msgs/Header header
builtin_interfaces/Time observation_stamp  # header.stamp of the Observation this answers
uint64 episode
uint32 step
float64[] continuous             # continuous part, inside the environment's action box
int64[] discrete                 # discrete part, one index per discrete dimension
uint8 source                     # one of the SOURCE_* constants
float32 latency_ms               # observation received -> action published, in the agent
