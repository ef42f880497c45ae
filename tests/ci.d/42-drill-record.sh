#!/usr/bin/env bash
# CI suite: a drill's recording is complete enough to retrain from.
#  1. launch_scripts/drill --record BAG: CartPole-v1 lockstep, the committed checkpoint,
#     rz_attacker uniform ε 0.1 throughout, 3 episodes.
#  2. `rz_bags info --json BAG`: the agent's topics plus the StepFeedback, PerturbationInfo and
#     clean Observation topics it taps, one StepFeedback and PerturbationInfo per bridge step,
#     every episode closed by its terminal feedback.
#  3. `rz_train train --from-bags BAG --algo smuzero --updates 8 --init assets/cartpole_smuzero`
#     succeeds; offline_data.json: every episode read, steps > 0, mode `uniform`, none incomplete.
# Hard timeouts on every step; unique ROS_DOMAIN_ID; LOCALHOST discovery.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=../../launch_scripts/lib.sh
source launch_scripts/lib.sh
rz_setup
export ROS_DOMAIN_ID="${RZ_TEST_DOMAIN_ID:-$(( 100 + $$ % 50 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-drill-record.XXXXXX")"
CKPT=assets/cartpole_smuzero
fail() { echo "42-drill-record: FAILED: $*" >&2; for f in "$RZ_LOG"/drill/*.err "$RZ_LOG"/*.err; do [ -e "$f" ] || continue; echo "--- $f" >&2; tail -n 15 "$f" >&2; done; exit 1; }
echo "-- 42-drill-record: domain $ROS_DOMAIN_ID, logs $RZ_LOG"
[ -f "$CKPT/config.json" ] || fail "no committed checkpoint at $CKPT"
timeout --kill-after=10 1200 cargo build -q -p rz_train --bin rz_train -p rz_bags --bins || fail "cargo build"

# 1. The drill, recording.
BAG="$RZ_LOG/drill.mcap"
timeout --kill-after=10 150 bash launch_scripts/drill --no-setup --episodes 3 --schedule "uniform@0.1:0-600" \
  --num-simulations 16 --deadline-ms 1000 --timeout-s 120 --record "$BAG" --log-dir "$RZ_LOG/drill" \
  > "$RZ_LOG/drill.out" 2> "$RZ_LOG/drill.err" || fail "drill (exit $?): $(tail -n 12 "$RZ_LOG/drill.out")"
timeout 60 "$RZ_BIN/rz_bags" info --json "$BAG" > "$RZ_LOG/info.json" 2> "$RZ_LOG/info.err" || fail "rz_bags info"
timeout 60 "$RZ_BIN/rz_bags" info "$BAG" || true

# 2 + 3. The bag, then retraining from it.
OUT="$RZ_LOG/offline"
timeout --kill-after=10 300 "$RZ_BIN/rz_train" train --from-bags "$BAG" --algo smuzero --updates 8 \
  --init "$CKPT" --out "$OUT" > "$RZ_LOG/train.out" 2> "$RZ_LOG/train.err" \
  || fail "rz_train train --from-bags (exit $?): $(tail -n 3 "$RZ_LOG/train.err")"
"$RZ_PYTHON" - "$RZ_LOG" "$OUT/offline_data.json" <<'PYEOF' || fail "assertions"
import json, os, sys
log, report = sys.argv[1], sys.argv[2]
bridge = [l for l in open(os.path.join(log, "drill", "bridge.out")) if '"rz_sim_bridge"' in l]
assert bridge, "no bridge summary"
b = json.loads(bridge[-1])
info = json.load(open(os.path.join(log, "info.json")))
by_type = {}
for t in info["topics"]:
    by_type.setdefault(t["type_name"].rsplit("/", 1)[-1], []).append((t["topic"], t["message_count"]))
print("bridge", {k: b[k] for k in ("status", "episodes", "steps")})
print("bag topics", by_type)
steps = b["steps"]
assert b["status"] == "ok" and b["episodes"] == 3 and steps > 0
for typ in ("StepFeedback", "PerturbationInfo", "Action", "SearchInfo"):
    assert len(by_type.get(typ, [])) == 1, f"expected one {typ} topic, found {by_type.get(typ)}"
assert by_type["StepFeedback"][0][1] == steps, "a StepFeedback is missing from the bag"
assert by_type["PerturbationInfo"][0][1] >= steps, "a PerturbationInfo is missing from the bag"
assert len(by_type.get("Observation", [])) == 2, "expected the clean and the perturbed Observation topics"
eps = info["episodes"]
assert len(eps) == 3 and all(e["complete"] and e["attack_modes"] == "uniform" for e in eps), eps
d = json.load(open(report))
print("offline_data", {k: d[k] for k in ("episodes", "steps", "modes", "incomplete", "empty", "steps_without_search_info", "mean_return")})
assert d["episodes"] >= 1 and d["steps"] > 0
assert d["modes"].get("uniform", 0) >= 1, "the attacker's mode was not recorded"
assert d["episodes"] == 3 and d["steps"] == steps and d["incomplete"] == 0, "episodes lost between drill and retraining"
print("drill record ok")
PYEOF
echo "42-drill-record: passed"
