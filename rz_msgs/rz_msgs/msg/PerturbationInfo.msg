# Published by the attacker node for every observation it forwards: what the agent saw
# against what the simulator measured. Invariant: linf <= eps.
std_msgs/Header header
builtin_interfaces/Time observation_stamp  # stamp of the clean Observation
uint64 episode
uint32 step
string mode                # none | uniform | gaussian | ppo | ddpg | mad
float64 eps                # l_inf radius of the perturbation ball
string eps_unit            # raw | normalized (whether eps applies to raw or running-normalised observations)
float64[] clean
float64[] perturbed
float64 linf               # max_i |perturbed_i - clean_i|
