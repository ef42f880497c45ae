#!/usr/bin/env bash
# CI suite: bag republishing (`rz_republish` of crate rz_node).
#  1. Rust end to end (rz_node/tests/republish_e2e.rs, its #[ignore]d DDS tests): synthetic bags
#     republished by the binary, received in-process by ros2-client subscribers and compared
#     field for field: rate 2 with a remapping (timing checked), rate max with --episodes and
#     --topics, a truncated bag (every complete chunk republished, exit status 3).
#  2. rclpy interop: `rz_bags record-synthetic` -> `rz_republish --rate 4 -r ...` -> one
#     rclpy subscriber per topic (Fast DDS matches on the ROS type names), every message
#     compared field for field with `rz_bags cat` of the same bag.
# Hard timeouts on every step; unique ROS_DOMAIN_ID; LOCALHOST discovery.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=../../launch_scripts/lib.sh
source launch_scripts/lib.sh
rz_setup
export ROS_DOMAIN_ID="${RZ_TEST_DOMAIN_ID:-$(( 150 + $$ % 70 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-republish.XXXXXX")"
trap 'rz_stop_all 3' EXIT
fail() { echo "45-republish: FAILED: $*" >&2; for f in "$RZ_LOG"/*.err; do [ -e "$f" ] || continue; echo "--- $f" >&2; tail -n 15 "$f" >&2; done; exit 1; }
echo "-- 45-republish: domain $ROS_DOMAIN_ID, logs $RZ_LOG"
timeout --kill-after=10 1200 cargo build -q -p rz_bags --bins || fail "cargo build -p rz_bags"

# 1. In-process ros2-client subscribers (the tests take domains ROS_DOMAIN_ID+1 .. +3).
RZ_TEST_DOMAIN_ID=$(( ROS_DOMAIN_ID + 1 )) timeout --kill-after=10 600 \
  cargo test -q -p rz_node --test republish_e2e -- --ignored || fail "republish_e2e"

# 2. rclpy receiver.
BAG="$RZ_LOG/synthetic.mcap"
timeout 60 "$RZ_BIN/rz_bags" record-synthetic "$BAG" --episodes 2 --steps 30 --rate 200 --flush-ms 50 \
  > "$RZ_LOG/record.out" 2> "$RZ_LOG/record.err" || fail "record-synthetic"
timeout 60 "$RZ_BIN/rz_bags" cat "$BAG" > "$RZ_LOG/expected.jsonl" || fail "rz_bags cat"
rz_start listener timeout --kill-after=5 120 "$RZ_PYTHON" rz_node/tests/ros/republish_listener.py \
  "$RZ_LOG/expected.jsonl" "$RZ_LOG/listener.json" 90 /rz/action=/republished/action
timeout --kill-after=5 120 "$RZ_BIN/rz_republish" "$BAG" --rate 4 -p wait_for_subscribers_s=30 \
  --ros-args -r /rz/action:=/republished/action > "$RZ_LOG/republish.out" 2> "$RZ_LOG/republish.err" \
  || fail "rz_republish (exit $?)"
listener_rc=0; wait "$(rz_pid listener)" || listener_rc=$?
cat "$RZ_LOG/listener.out"
[ "$listener_rc" = 0 ] || fail "rclpy listener (exit $listener_rc): $(cat "$RZ_LOG/listener.json" 2>/dev/null)"
grep -q '"without_subscriber":\[\]' "$RZ_LOG/republish.out" || fail "republishing started before every topic had a subscriber"
trap - EXIT
echo "45-republish: passed"
