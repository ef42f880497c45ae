#!/usr/bin/env bash
# ROS runtime benchmark (BENCHMARKS.md, "ROS runtime (rz_node)"):
#  - observation-in → action-out round trip at 50 simulations over loopback (rz_bench_node
#    publishes, rz_agent answers, separate processes) for a CartPole-sized (obs 4, Discrete(2))
#    and a Hopper-sized (obs 11, Box(3)) untrained network with the default sizes, and for the
#    committed CartPole checkpoint when present;
#  - lockstep episodes/s: the rclpy sim bridge (CartPole-v1) driven by rz_agent at 50 simulations.
#   bash rz_node/tests/ros/bench.sh [ROUND_TRIPS] [EPISODES]
set -euo pipefail
cd "$(dirname "$0")/../../.."
source launch_scripts/lib.sh
N="${1:-1000}"; EPISODES="${2:-10}"
[ -n "${RZ_BIN:-}" ] || rz_setup
source sim_bridge/env.sh
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 150 + $$ % 80 ))}" ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-bench.XXXXXX")"
trap 'rz_stop_all 3' EXIT
CKPT=assets/cartpole_smuzero
specs=("untrained:4:d2 4" "untrained:11:3 11")
[ -f "$CKPT/config.json" ] && specs=("$CKPT 4" "${specs[@]}")
i=0
for s in "${specs[@]}"; do
  set -- $s; i=$((i + 1))
  rz_start "agent$i" timeout 300 "$RZ_BIN/rz_agent" --checkpoint "$1" --num-simulations 50 --deadline-ms 1000 \
    --ros-args -r "__ns:=/bench$i" -p max_obs_age_ms:=0 -p search_info_topic:=
  out="$(timeout 300 "$RZ_BIN/rz_bench_node" --obs-dim "$2" --count "$N" --ns "/bench$i")"
  rz_stop "agent$i" 5
  echo "{\"checkpoint\": \"$1\", \"bench\": $out, \"agent\": $(rz_json "agent$i" rz_agent)}"
done
ck="$CKPT"; [ -f "$CKPT/config.json" ] || ck=untrained:4:d2
rz_start agentL timeout 600 "$RZ_BIN/rz_agent" --checkpoint "$ck" --num-simulations 50 --ros-args -r __ns:=/benchL
timeout 600 "$RZ_PYTHON" -m rz_sim_bridge --ros-args -r __ns:=/benchL -p env_id:=CartPole-v1 -p mode:=lockstep \
  -p seed:=0 -p max_episodes:="$EPISODES" > "$RZ_LOG/bridgeL.out" 2> "$RZ_LOG/bridgeL.err"
rz_stop agentL 5
echo "{\"lockstep_checkpoint\": \"$ck\", \"bridge\": $(tail -n 1 "$RZ_LOG/bridgeL.out"), \"agent\": $(rz_json agentL rz_agent)}"
trap - EXIT
