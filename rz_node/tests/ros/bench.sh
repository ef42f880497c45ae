#!/usr/bin/env bash
# ROS runtime benchmark (BENCHMARKS.md, "ROS runtime (rz_node)"), three parts:
#  - latency: observation-in → action-out round trip at 50 simulations over loopback
#    (rz_bench_node publishes, rz_agent answers, separate processes) for a CartPole-sized
#    (obs 4, Discrete(2)) and a Hopper-sized (obs 11, Box(3)) untrained network with the default
#    sizes, and for the committed CartPole checkpoint when present;
#  - lockstep: episodes/s of the rclpy sim bridge (CartPole-v1) driven by rz_agent at 50 sims;
#  - recording: the same round trip with recording off and on (`-p record:=<temp>.mcap`) for
#    the CartPole checkpoint (when present) and the Hopper-sized net, SearchInfo published (so
#    recorded) in both modes. REC_PAIRS off/on pairs run alternately, so both modes see the
#    same background load, seed and observation sequence; every sample is kept and pooled.
#    Writes ${RZ_BENCH_REC_JSON:-results/bench/ros_recording.json} (bench_recording.py).
#   bash rz_node/tests/ros/bench.sh [ROUND_TRIPS] [EPISODES] [REC_PAIRS]
#  - defense (not a default part): the latency part's round trip for the CartPole checkpoint
#    bare and with each run-time defense of issue 29 on;
#  - scaling (not a default part): the same round trip for the CartPole checkpoint at 8, 16, 50,
#    100 and 200 simulations, each root rule (issue 32);
#   RZ_BENCH_PARTS="latency lockstep recording" (the default) picks parts; RZ_BIN=<dir with the
#   binaries> skips the set-up and the build.
set -euo pipefail
cd "$(dirname "$0")/../../.."
source launch_scripts/lib.sh
N="${1:-1000}"; EPISODES="${2:-10}"; REC_PAIRS="${3:-3}"
PARTS="${RZ_BENCH_PARTS:-latency lockstep recording}"
REC_JSON="${RZ_BENCH_REC_JSON:-results/bench/ros_recording.json}"
has_part() { case " $PARTS " in *" $1 "*) return 0 ;; *) return 1 ;; esac; }
[ -n "${RZ_BIN:-}" ] || rz_setup
source sim_bridge/env.sh
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 150 + $$ % 80 ))}" ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-bench.XXXXXX")"
trap 'rz_stop_all 3' EXIT
CKPT=assets/cartpole_smuzero
i=0
if has_part latency; then
  specs=("untrained:4:d2 4" "untrained:11:3 11")
  [ -f "$CKPT/config.json" ] && specs=("$CKPT 4" "${specs[@]}")
  for s in "${specs[@]}"; do
    set -- $s; i=$((i + 1))
    rz_start "agent$i" timeout 300 "$RZ_BIN/rz_agent" --checkpoint "$1" --num-simulations 50 --deadline-ms 1000 \
      --ros-args -r "__ns:=/bench$i" -p max_obs_age_ms:=0 -p search_info_topic:=
    out="$(timeout 300 "$RZ_BIN/rz_bench_node" --obs-dim "$2" --count "$N" --ns "/bench$i")"
    rz_stop "agent$i" 5
    echo "{\"checkpoint\": \"$1\", \"bench\": $out, \"agent\": $(rz_json "agent$i" rz_agent)}"
  done
fi
if has_part defense; then
  # The run-time defenses' cost (issue 29): the committed CartPole checkpoint at 50 simulations,
  # bare, with the eps-ball max-min, with the bias filter (its committed dynamics.json), and
  # with both, radius 0.05 raw. Not in the default parts: RZ_BENCH_PARTS=defense.
  for d in "none none" "ball,radius=0.05 none" "none bias,radius=0.05" "ball,radius=0.05 bias,radius=0.05"; do
    set -- $d; i=$((i + 1))
    rz_start "agent$i" timeout 300 "$RZ_BIN/rz_agent" --checkpoint "$CKPT" --num-simulations 50 --deadline-ms 1000 \
      --ros-args -r "__ns:=/bench$i" -p max_obs_age_ms:=0 -p search_info_topic:= -p "defense:=$1" -p "filter:=$2"
    out="$(timeout 300 "$RZ_BIN/rz_bench_node" --obs-dim 4 --count "$N" --ns "/bench$i")"
    rz_stop "agent$i" 5
    echo "{\"defense\": \"$1\", \"filter\": \"$2\", \"bench\": $out, \"agent\": $(rz_json "agent$i" rz_agent)}"
  done
fi
if has_part scaling; then
  # Node latency against the search budget and root rule (issue 32): RZ_BENCH_PARTS=scaling.
  for root in puct gumbel; do
    for sims in 8 16 50 100 200; do
      i=$((i + 1))
      rz_start "agent$i" timeout 300 "$RZ_BIN/rz_agent" --checkpoint "$CKPT" --num-simulations "$sims" \
        --deadline-ms 1000 --ros-args -r "__ns:=/bench$i" -p max_obs_age_ms:=0 -p search_info_topic:= \
        -p "search_root:=$root"
      out="$(timeout 300 "$RZ_BIN/rz_bench_node" --obs-dim 4 --count "$N" --ns "/bench$i")"
      rz_stop "agent$i" 5
      echo "{\"root\": \"$root\", \"simulations\": $sims, \"bench\": $out, \"agent\": $(rz_json "agent$i" rz_agent)}"
    done
  done
fi
if has_part lockstep; then
  ck="$CKPT"; [ -f "$CKPT/config.json" ] || ck=untrained:4:d2
  rz_start agentL timeout 600 "$RZ_BIN/rz_agent" --checkpoint "$ck" --num-simulations 50 --ros-args -r __ns:=/benchL
  timeout 600 "$RZ_PYTHON" -m rz_sim_bridge --ros-args -r __ns:=/benchL -p env_id:=CartPole-v1 -p mode:=lockstep \
    -p seed:=0 -p max_episodes:="$EPISODES" > "$RZ_LOG/bridgeL.out" 2> "$RZ_LOG/bridgeL.err"
  rz_stop agentL 5
  echo "{\"lockstep_checkpoint\": \"$ck\", \"bridge\": $(tail -n 1 "$RZ_LOG/bridgeL.out"), \"agent\": $(rz_json agentL rz_agent)}"
fi
if has_part recording; then
  specs=("untrained:11:3 11")
  [ -f "$CKPT/config.json" ] && specs=("$CKPT 4" "${specs[@]}")
  runs="$RZ_LOG/recording_runs.jsonl"; : > "$runs"
  for s in "${specs[@]}"; do
    set -- $s
    for pair in $(seq 1 "$REC_PAIRS"); do
      for mode in off on; do
        i=$((i + 1)); tag="rec$i"; bag="$RZ_LOG/$tag.mcap"; rec=()
        [ "$mode" = on ] && rec=(-p "record:=$bag")
        load1="$(cut -d' ' -f1 /proc/loadavg)"
        rz_start "$tag" timeout 300 "$RZ_BIN/rz_agent" --checkpoint "$1" --num-simulations 50 --deadline-ms 1000 \
          --ros-args -r "__ns:=/$tag" -p max_obs_age_ms:=0 "${rec[@]}"
        out="$(timeout 300 "$RZ_BIN/rz_bench_node" --obs-dim "$2" --count "$N" --ns "/$tag" \
          --samples "$RZ_LOG/$tag.samples.json")"
        rz_stop "$tag" 20
        bytes=0; [ -f "$bag" ] && bytes="$(stat -c %s "$bag")" && rm -f "$bag"
        echo "{\"checkpoint\": \"$1\", \"mode\": \"$mode\", \"pair\": $pair, \"load1\": $load1, \"bag_bytes\": $bytes, \"samples\": \"$RZ_LOG/$tag.samples.json\", \"bench\": $out, \"agent\": $(rz_json "$tag" rz_agent)}" >> "$runs"
        echo "recording $mode ($1, pair $pair): $out" >&2
      done
    done
  done
  python3 rz_node/tests/ros/bench_recording.py "$runs" "$REC_JSON" \
    "RZ_BENCH_PARTS=recording bash rz_node/tests/ros/bench.sh $N $EPISODES $REC_PAIRS"
  echo "wrote $REC_JSON"
fi
trap - EXIT
