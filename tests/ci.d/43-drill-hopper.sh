#!/usr/bin/env bash
# CI suite: the committed Hopper policy (assets/hopper_robustzero: RobustZero, trained through
# rz_gym workers) on the bridge's MuJoCo Hopper-v5 over ROS 2, end to end:
#  1. launch_scripts/drill --env Hopper-v5 --checkpoint assets/hopper_robustzero, lockstep,
#     rz_attacker uniform ε 0.05 (raw) throughout, 2 episodes, recording a bag; the agent
#     answers every observation by search (the observation normaliser loaded with the weights).
#  2. `rz_train train --from-bags BAG --init assets/hopper_robustzero` (a gymnasium env offline:
#     the spaces from a worker, the normaliser from the recorded observations) succeeds with
#     every recorded episode read.
# Hard timeouts on every step; unique ROS_DOMAIN_ID; LOCALHOST discovery.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=../../launch_scripts/lib.sh
source launch_scripts/lib.sh
rz_setup
export ROS_DOMAIN_ID="${RZ_TEST_DOMAIN_ID:-$(( 150 + $$ % 50 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-drill-hopper.XXXXXX")"
CKPT=assets/hopper_robustzero
fail() { echo "43-drill-hopper: FAILED: $*" >&2; for f in "$RZ_LOG"/drill/*.err "$RZ_LOG"/*.err; do [ -e "$f" ] || continue; echo "--- $f" >&2; tail -n 15 "$f" >&2; done; exit 1; }
echo "-- 43-drill-hopper: domain $ROS_DOMAIN_ID, logs $RZ_LOG"
[ -f "$CKPT/checkpoint/obs_norm.json" ] || fail "no committed Hopper checkpoint at $CKPT"
timeout --kill-after=10 1200 cargo build -q -p rz_train --bin rz_train || fail "cargo build"

BAG="$RZ_LOG/hopper.mcap"
timeout --kill-after=10 240 bash launch_scripts/drill --no-setup --env Hopper-v5 --checkpoint "$CKPT" \
  --episodes 2 --schedule "uniform@0.05:0-600" --num-simulations 16 --deadline-ms 1000 --timeout-s 200 \
  --record "$BAG" --log-dir "$RZ_LOG/drill" > "$RZ_LOG/drill.out" 2> "$RZ_LOG/drill.err" \
  || fail "drill (exit $?): $(tail -n 12 "$RZ_LOG/drill.out")"
cat "$RZ_LOG/drill.out" | sed -n '/drill summary/,$p'
OUT="$RZ_LOG/offline"
timeout --kill-after=10 300 "$RZ_BIN/rz_train" train --from-bags "$BAG" --algo smuzero --updates 4 \
  --init "$CKPT" --out "$OUT" > "$RZ_LOG/train.out" 2> "$RZ_LOG/train.err" \
  || fail "rz_train train --from-bags (exit $?): $(tail -n 3 "$RZ_LOG/train.err")"
"$RZ_PYTHON" - "$RZ_LOG" "$OUT/offline_data.json" <<'PYEOF' || fail "assertions"
import json, os, sys
log, report = sys.argv[1], sys.argv[2]
bridge = [l for l in open(os.path.join(log, "drill", "bridge.out")) if '"rz_sim_bridge"' in l]
assert bridge, "no bridge summary"
b = json.loads(bridge[-1])
assert b["status"] == "ok" and b["episodes"] == 2 and b["steps"] > 0, b
out = open(os.path.join(log, "drill.out")).read()
assert " 0 fallback" in out, "the agent fell back instead of searching"
d = json.load(open(report))
print("offline_data", {k: d[k] for k in ("episodes", "steps", "modes", "incomplete")})
assert d["episodes"] == 2 and d["steps"] == b["steps"] and d["incomplete"] == 0, d
print("hopper drill ok")
PYEOF
echo "43-drill-hopper: passed"
