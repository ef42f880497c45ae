#!/usr/bin/env bash
# CI suite: the ROS runtime end to end (rz_node).
#  1. e2e: rclpy sim bridge (CartPole-v1, lockstep, 3 short episodes, then a restarted bridge
#     for 3 more) → rz_attacker (uniform, ε 0.1) → rz_agent → bridge, with an rclpy observer on the agent's Actions and the
#     attacker's PerturbationInfo (interop both ways). Asserts: episodes complete, no stale /
#     invalid / republished actions, every linf ≤ ε, the agent answered every observation.
#  2. bad input: an rclpy publisher sends NaN, Inf, wrong length, out-of-order and stale
#     stamps, a 10,000-message burst, then vanishes and comes back; every case must be answered
#     (fallback where due), the agent must stay up, exit 0 on SIGTERM, and count each case.
#  3. deadline: a Hopper-sized agent at 400 simulations and deadline_ms 0.3 answers every round
#     trip of rz_bench_node: with the full budget by fallbacks counted as deadline misses, with
#     anytime search by searches stopped at the deadline.
#  4. publishers: a second publisher mid-drill under publishers:=any, first (alarm), first
#     (refuse) and allow-list (refuse, the first publisher's writer GUID); with refuse no
#     intruder observation is searched (checked from the agent's bag).
#  5. kill and restart: the attacker, then the bridge, SIGKILLed mid-drill and started again;
#     the agent keeps serving, counts both gaps and follows the new run.
# Hard timeouts on every step; unique ROS_DOMAIN_ID; LOCALHOST discovery.
# Checkpoint: assets/cartpole_smuzero when committed, else an untrained CartPole-sized net.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=../../launch_scripts/lib.sh
source launch_scripts/lib.sh
rz_setup
timeout --kill-after=10 1200 cargo build -q -p rz_bags --bins || { echo "40-ros-e2e: cargo build rz_bags failed" >&2; exit 1; }
export ROS_DOMAIN_ID="${RZ_TEST_DOMAIN_ID:-$(( 150 + $$ % 80 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-ros-e2e.XXXXXX")"
trap 'rz_stop_all 3' EXIT
CKPT=assets/cartpole_smuzero
[ -f "$CKPT/config.json" ] || CKPT=untrained:4:d2
LIMIT="${RZ_ROS_E2E_LIMIT_S:-120}"
fail() { echo "40-ros-e2e: FAILED: $*" >&2; for f in "$RZ_LOG"/*.err; do echo "--- $f" >&2; tail -n 15 "$f" >&2; done; exit 1; }
echo "-- 40-ros-e2e: domain $ROS_DOMAIN_ID, checkpoint $CKPT, logs $RZ_LOG"

# 1. End to end.
NS=/e2e_$$
rz_start observer timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" rz_node/tests/ros/observer.py "$NS" "$RZ_LOG/observer.json" "$LIMIT"
rz_start agent timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_agent" --checkpoint "$CKPT" --num-simulations 16 \
  --deadline-ms 1000 --ros-args -r "__ns:=$NS" -r observation:=perturbed_observation
rz_start attacker timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_attacker" --mode uniform --eps 0.1 --ros-args -r "__ns:=$NS"
sleep 1
rz_start bridge timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" -m rz_sim_bridge --ros-args -r "__ns:=$NS" \
  -p env_id:=CartPole-v1 -p mode:=lockstep -p seed:=0 -p max_episodes:=3 \
  -p "env_kwargs:='{\"max_episode_steps\": 40}'" -p action_timeout_s:=10.0
bridge_rc=0; wait "$(rz_pid bridge)" || bridge_rc=$?
[ "$bridge_rc" = 0 ] || fail "bridge exit $bridge_rc"
# The simulator restarted against the running attacker and agent: its counters start again at
# episode 0 step 0 behind the attacker's one writer, and the agent must follow at once (it used
# to answer every observation of the second run with the fallback, as out of order).
rz_start bridge2 timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" -m rz_sim_bridge --ros-args -r "__ns:=$NS" \
  -p env_id:=CartPole-v1 -p mode:=lockstep -p seed:=0 -p max_episodes:=3 \
  -p "env_kwargs:='{\"max_episode_steps\": 40}'" -p action_timeout_s:=10.0
bridge_rc=0; wait "$(rz_pid bridge2)" || bridge_rc=$?
sleep 0.5
rz_stop attacker 5; rz_stop agent 5; rz_stop observer 5
[ "$bridge_rc" = 0 ] || fail "second bridge exit $bridge_rc"
"$RZ_PYTHON" - "$RZ_LOG" <<'PYEOF' || fail "e2e assertions"
import json, os, sys
log = sys.argv[1]
def last(name, key):
    lines = [l for l in open(os.path.join(log, name + ".out")) if f'"{key}"' in l]
    assert lines, f"no {key} summary in {name}.out"
    return json.loads(lines[-1])
b, ag, at = last("bridge", "rz_sim_bridge"), last("agent", "rz_agent"), last("attacker", "rz_attacker")
b2 = last("bridge2", "rz_sim_bridge")
print("returns", b["returns"], "after the restart", b2["returns"])
assert b2["status"] == "ok" and b2["episodes"] == 3, "the restarted simulator's episodes did not complete"
assert b2["stale_actions"] == 0 and b2["invalid_actions"] == 0
assert ag["runs_followed"] >= 1, "the agent did not follow the restarted run"
assert sum(b2["returns"]) >= 0.5 * sum(b["returns"]), "the restarted run returns far less (the old gate: 8/10/10)"
ob = json.load(open(os.path.join(log, "observer.json")))
print("bridge", {k: b[k] for k in ("status", "episodes", "steps", "stale_actions", "invalid_actions", "republished_observations", "steps_per_s")})
print("agent", {k: ag[k] for k in ("observations", "actions", "search_actions", "fallback_actions", "deadline_misses", "rejected", "latency_p50_ms", "latency_p99_ms")})
print("attacker", {k: at[k] for k in ("observations", "max_linf", "eps_violations")})
print("observer", {k: ob[k] for k in ("actions", "sources", "perturbations", "max_linf", "max_excess", "linf_mismatch", "modes")})
assert b["status"] == "ok" and b["episodes"] == 3, "episodes did not complete"
assert b["stale_actions"] == 0 and b["invalid_actions"] == 0 and b["republished_observations"] == 0
steps = b["steps"] + b2["steps"]
assert ag["observations"] >= steps and ag["actions"] == ag["observations"], "agent missed observations"
assert ag["search_actions"] >= steps, "observations of a run answered by the fallback"
assert sum(ag["rejected"].values()) == 0
assert at["observations"] >= steps and at["eps_violations"] == 0 and at["max_linf"] <= 0.1
assert ob["perturbations"] >= steps and ob["max_excess"] <= 0.0 and ob["linf_mismatch"] == 0
assert ob["max_linf"] > 0.0, "uniform attack perturbed nothing"
assert ob["actions"] >= steps, f"rclpy observer got {ob['actions']} Actions for {steps} steps"
assert all(k[2] == 1 and k[3] == 0 for k in ob["keys"]), "CartPole actions must carry one discrete index"
print("e2e ok")
PYEOF

# 2. Bad input (untrained CartPole-sized net: only the gate and fallbacks matter here).
NS=/bad_$$
rz_start agent_bad timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_agent" --checkpoint untrained:4:d2 \
  --num-simulations 8 --fallback policy-head-only --ros-args -r "__ns:=$NS" -p sim_timeout_s:=2.0 -p max_obs_age_ms:=1000.0
bad_rc=0
timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" rz_node/tests/ros/bad_input.py "$NS" "$RZ_LOG/bad.json" || bad_rc=$?
pid="$(rz_pid agent_bad)"
kill -0 "$pid" 2>/dev/null || fail "rz_agent died during the bad-input drill"
kill -TERM "$pid"; agent_rc=0; wait "$pid" || agent_rc=$?
[ "$bad_rc" = 0 ] || fail "bad-input cases failed (exit $bad_rc): $(cat "$RZ_LOG/bad.json" 2>/dev/null)"
[ "$agent_rc" = 0 ] || fail "rz_agent exit $agent_rc after SIGTERM"
"$RZ_PYTHON" - "$RZ_LOG" <<'PYEOF' || fail "bad-input counters"
import json, os, sys
log = sys.argv[1]
lines = [l for l in open(os.path.join(log, "agent_bad.out")) if '"rz_agent"' in l]
ag = json.loads(lines[-1])
print("agent", ag)
r = ag["rejected"]
assert r.get("non_finite", 0) >= 2 and r.get("wrong_length", 0) >= 1
assert r.get("out_of_order", 0) >= 1 and r.get("stale", 0) >= 1
assert r.get("out_of_envelope", 0) >= 1, "the absurd value was searched"
assert ag["runs_followed"] >= 1, "the restarted counters were not followed"
assert ag["writers_seen"] >= 3 and ag["unexpected_publishers"] == 0, "publishers: sim, intruder, sim2 (policy any)"
bad = json.load(open(os.path.join(log, "bad.json")))
if bad["burst"]["answered"] < bad["burst"]["sent"]:
    assert ag["lost_observations"] > 0, "the burst's dropped observations were not counted"
assert ag["actions"] == ag["observations"], "an observation went unanswered"
assert ag["sim_silences"] >= 1, "the vanished simulator was not noticed"
err = open(os.path.join(log, "agent_bad.err")).read()
assert err.count("non_finite:") <= 2, "NaN/Inf warnings are not rate-limited"
print("bad input ok")
PYEOF
# 3. Deadline misses: 400 simulations cannot fit 0.3 ms. With the full-budget search
#    (anytime:=false) the deadline passes and the fallback answers; with anytime search (the
#    default) the search stops at the deadline and answers with fewer simulations.
for mode in full anytime; do
  any=false; [ "$mode" = anytime ] && any=true
  NS="/deadline_${mode}_$$"
  rz_start "agent_dl_$mode" timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_agent" --checkpoint untrained:11:3 \
    --num-simulations 400 --deadline-ms 0.3 --fallback policy-head-only --ros-args -r "__ns:=$NS" \
    -p "anytime:=$any" -p deadline_margin_ms:=0.1
  timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_bench_node" --obs-dim 11 --count 200 --warmup 10 --ns "$NS" \
    > "$RZ_LOG/bench_dl_$mode.out" 2> "$RZ_LOG/bench_dl_$mode.err" || fail "rz_bench_node against the $mode agent"
  rz_stop "agent_dl_$mode" 5
done
"$RZ_PYTHON" - "$RZ_LOG" <<'PYEOF' || fail "deadline counters"
import json, os, sys
log = sys.argv[1]
for mode in ("full", "anytime"):
    b = json.loads(open(os.path.join(log, f"bench_dl_{mode}.out")).read().strip().splitlines()[-1])
    ag = json.loads([l for l in open(os.path.join(log, f"agent_dl_{mode}.out")) if '"rz_agent"' in l][-1])
    print(mode, "bench", {k: b[k] for k in ("n", "lost", "fallbacks", "rtt_p50_ms", "rtt_p99_ms")})
    print(mode, "agent", {k: ag[k] for k in ("observations", "actions", "search_actions", "fallback_actions",
                                             "deadline_misses", "worker_busy", "truncated_searches", "simulations_p50")})
    assert b["lost"] == 0 and b["n"] == 200, "round trips lost"
    assert ag["actions"] == ag["observations"]
    if mode == "full":
        assert b["fallbacks"] > 0 and ag["deadline_misses"] > 0 and ag["fallback_actions"] > 0
        assert ag["truncated_searches"] == 0
    else:
        assert ag["search_actions"] > 0 and ag["truncated_searches"] > 0, "anytime search never answered"
        assert ag["simulations_p50"] < 400
print("deadline ok")
PYEOF
# 4. Publisher policy: a second publisher appears mid-drill; any | first (alarm) | first (refuse) |
#    allow-list (refuse) naming the first publisher's writer GUID (the script writes it first).
for policy in any:alarm first:alarm first:refuse allow-list:refuse; do
  pol="${policy%%:*}"; on="${policy##*:}"; name="agent_pub_${pol}_${on}"
  NS="/pub_${pol//-/_}_${on}_$$"; gid="$RZ_LOG/$name.gid"
  timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" rz_node/tests/ros/publishers.py "$NS" "$RZ_LOG/$name.json" "$gid" \
    > "$RZ_LOG/$name.py.out" 2>&1 &
  py=$!
  for _ in $(seq 100); do [ -s "$gid" ] && break; sleep 0.1; done
  [ -s "$gid" ] || fail "publishers.py ($policy) wrote no GUID: $(tail -n 5 "$RZ_LOG/$name.py.out")"
  allow=(); [ "$pol" = allow-list ] && allow=(-p "allowed_publishers:=[\"$(cat "$gid")\"]")
  rz_start "$name" timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_agent" --checkpoint untrained:4:d2 \
    --num-simulations 8 --ros-args -r "__ns:=$NS" -p "publishers:=$pol" -p "on_unexpected:=$on" \
    -p "record:=$RZ_LOG/$name.mcap" "${allow[@]}"
  wait "$py" || fail "publishers.py ($policy): $(tail -n 5 "$RZ_LOG/$name.py.out")"
  rz_stop "$name" 5
  timeout 60 "$RZ_BIN/rz_bags" cat "$RZ_LOG/$name.mcap" > "$RZ_LOG/$name.jsonl" || fail "rz_bags cat ($policy)"
  "$RZ_PYTHON" - "$RZ_LOG" "$name" "$pol" "$on" <<'PYEOF' || fail "publisher policy $policy"
import json, os, sys
log, name, pol, on = sys.argv[1:]
ag = json.loads([l for l in open(os.path.join(log, name + ".out")) if '"rz_agent"' in l][-1])
got = json.load(open(os.path.join(log, name + ".json")))
err = open(os.path.join(log, name + ".err")).read()
print(pol, on, got, {k: ag[k] for k in ("writers_seen", "unexpected_publishers", "rejected")})
assert all(s == 0 for s in got["sim"]), "the first publisher was not searched"
assert all(s is not None for s in got["intruder"]), "an intruder observation went unanswered"
assert ag["writers_seen"] == 2
bag = [json.loads(l) for l in open(os.path.join(log, name + ".jsonl"))]
acts = [l["message"] for l in bag if l["type"].endswith("/Action")]
diag = [l["message"] for l in bag if l["type"].endswith("/AgentDiagnostics")]
intr = [a for a in acts if a["header"]["frame_id"] == "intruder"]
assert len(intr) == 5, f"{len(intr)} intruder answers in the bag"
if pol == "any":
    assert ag["unexpected_publishers"] == 0 and all(s == 0 for s in got["intruder"])
else:
    assert ag["unexpected_publishers"] == 1, "no alarm for the second publisher"
    assert "[ERROR] unexpected publisher" in err
    assert diag and max(x["unexpected_publishers"] for x in diag) == 1, "the alarm is not in the bag"
    if on == "refuse":
        assert all(s != 0 for s in got["intruder"]), "an intruder observation was searched"
        assert all(a["source"] != 0 for a in intr), "the bag shows a searched intruder observation"
        assert ag["rejected"].get("unexpected_publisher", 0) == 5
    else:
        assert all(s == 0 for s in got["intruder"]), "alarm must not refuse"
print("publisher policy", pol, on, "ok")
PYEOF
done
# 5. Kill and restart: SIGKILL the attacker mid-drill and start a new one, then SIGKILL the bridge
#    mid-episode and start a new one; the agent keeps serving, counts the gaps and follows.
kill9() { local p; p="$(rz_pid "$1")"; pkill -KILL -P "$p" 2>/dev/null || true; kill -KILL "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; }
NS=/kill_$$
# action_timeout_s 3: the bridge's watchdog republishes the observation the killed attacker
# swallowed after 3 s (and gives up after 6 s), by when the new attacker is up.
bridge_args=(--ros-args -r "__ns:=$NS" -p env_id:=CartPole-v1 -p mode:=lockstep -p seed:=0
  -p "env_kwargs:='{\"max_episode_steps\": 40}'" -p action_timeout_s:=3.0)
rz_start agent_k timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_agent" --checkpoint "$CKPT" --num-simulations 16 \
  --deadline-ms 1000 --ros-args -r "__ns:=$NS" -r observation:=perturbed_observation -p sim_timeout_s:=1.0 \
  -p diagnostics_period_s:=0.25
rz_start attacker_k1 timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_attacker" --mode uniform --eps 0.1 --ros-args -r "__ns:=$NS"
sleep 1
rz_start bridge_k1 timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" -m rz_sim_bridge "${bridge_args[@]}" -p max_episodes:=1000
sleep 4; kill9 attacker_k1; sleep 1.5
rz_start attacker_k2 timeout --kill-after=5 "$LIMIT" "$RZ_BIN/rz_attacker" --mode uniform --eps 0.1 --ros-args -r "__ns:=$NS"
sleep 4; kill9 bridge_k1; sleep 2.5
rz_start bridge_k2 timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" -m rz_sim_bridge "${bridge_args[@]}" -p max_episodes:=2
bridge_rc=0; wait "$(rz_pid bridge_k2)" || bridge_rc=$?
kill -0 "$(rz_pid agent_k)" 2>/dev/null || fail "rz_agent died when the attacker or the bridge was killed"
rz_stop attacker_k2 5; rz_stop agent_k 5
[ "$bridge_rc" = 0 ] || fail "bridge after the kill: exit $bridge_rc"
"$RZ_PYTHON" - "$RZ_LOG" <<'PYEOF' || fail "kill and restart"
import json, os, sys
log = sys.argv[1]
last = lambda n, k: json.loads([l for l in open(os.path.join(log, n + ".out")) if f'"{k}"' in l][-1])
ag, b = last("agent_k", "rz_agent"), last("bridge_k2", "rz_sim_bridge")
print("agent", {k: ag[k] for k in ("observations", "actions", "search_actions", "sim_silences", "runs_followed", "writers_seen", "rejected")})
print("bridge after the kill", {k: b[k] for k in ("status", "episodes", "steps", "returns", "stale_actions")})
assert b["status"] == "ok" and b["episodes"] == 2, "the restarted bridge's episodes did not complete"
assert ag["actions"] == ag["observations"], "an observation went unanswered"
assert ag["sim_silences"] >= 2, "the two gaps were not counted"
assert ag["writers_seen"] >= 2, "the restarted attacker is a new writer"
assert ag["runs_followed"] >= 1, "the restarted bridge's run was not followed"
assert sum(ag["rejected"].values()) == 0, ag["rejected"]
print("kill and restart ok")
PYEOF
trap - EXIT
echo "40-ros-e2e: passed"
