# What the simulator reports after applying one Action (the reward signal is never part of
# the agent's observation; it is published for recording, evaluation and attackers).
std_msgs/Header header
uint64 episode
uint32 step                # index of the step that produced this feedback (0-based)
float64 reward
bool terminated            # the MDP reached a terminal state
bool truncated             # the episode was cut by a time limit
float64 episode_return     # undiscounted return of the episode so far, this reward included
