# Running statistics of an agent node, published periodically on its diagnostics topic.
std_msgs/Header header
uint64 observations_received
uint64 actions_published
uint64 deadline_misses       # actions answered with the fallback because search ran past deadline_ms
uint64 rejected_observations # NaN/Inf, wrong length, stale or out-of-order stamps
float32 latency_p50_ms
float32 latency_p99_ms
float32 latency_max_ms
