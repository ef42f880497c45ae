# Running statistics of an agent node, published periodically on its diagnostics topic.
std_msgs/Header header
uint64 observations_received
uint64 actions_published
uint64 deadline_misses       # actions answered with the fallback because search ran past deadline_ms
uint64 rejected_observations # NaN/Inf, wrong length, out of envelope, out of order, stale, refused publisher
float32 latency_p50_ms
float32 latency_p99_ms
float32 latency_max_ms
uint64 lost_observations     # gaps in the publishers' sequence numbers (keep-last overflow, network loss)
uint64 publishers_seen       # distinct writers seen on the observation topic
uint64 unexpected_publishers # writers the publisher policy did not expect (alarms)
uint64 runs_followed         # restarts of a publisher's episode/step counters that the agent followed
uint64 observation_gaps      # silences of the observation stream longer than sim_timeout_s
