# The agent's search result for one Observation: what offline retraining (Reanalyse) and
# analysis need besides the Action itself.
std_msgs/Header header
builtin_interfaces/Time observation_stamp
uint64 episode
uint32 step
float32 root_value                 # search value estimate at the root
uint32 num_simulations
uint32 num_sampled                 # K, the number of sampled root actions
uint32 continuous_dim              # length of one sampled continuous action
uint32 discrete_dim                # length of one sampled discrete action
float64[] sampled_continuous       # K x continuous_dim, row-major
int64[] sampled_discrete           # K x discrete_dim, row-major
float32[] visit_policy             # K visit fractions over the sampled actions (sums to 1)
