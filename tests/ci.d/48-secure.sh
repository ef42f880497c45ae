#!/usr/bin/env bash
# CI suite: DDS Security (issue 31 part 2), the nodes built with `cargo build -p rz_node
# --features secure` and a keystore from launch_scripts/make_keystore.sh.
#  1. Refusals: a plain build with ROS_SECURITY_ENABLE=true; the secure build under Enforce with
#     a missing enclave, an identity certificate of another CA, permissions signed by another
#     CA, permissions of another subject and a tampered governance. Each exits non-zero, naming
#     the cause, before it joins the graph.
#  2. Intruders: a secured rz_agent and a secured rz_bench_node (own enclaves) in one domain;
#     meanwhile, on the agent's topics, a plain rz_bench_node (RustDDS, no credentials), the
#     same with credentials of another CA for the same subject (CN=/bench), and a plain rclpy
#     subscriber (Fast DDS). Asserts: every legitimate observation answered; no intruder
#     received anything or got an answer; the agent saw one writer and exactly the legitimate
#     observations; a plain `rz topic list` does not discover the agent's own topics
#     (diagnostics, search_info; one with credentials does). Control: the plain probe against a plain agent is answered.
#  3. Drills: launch_scripts/drill --secure and the plain drill, same seed, clean schedule,
#     deadline 1000 ms (no fallback): the same returns; every secured node says DDS Security on.
#  4. Fast DDS (pip, used by rclpy): an rclpy node given an enclave must fail with "doesn't have
#     the security libraries" (the documented gap; if it ever passes, the docs are out of date).
# Hard timeouts on every step; unique ROS_DOMAIN_ID (and the next five); LOCALHOST discovery.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=../../launch_scripts/lib.sh
source launch_scripts/lib.sh
# The secure build links OpenSSL (openssl-sys): install its headers when the machine lacks them.
if ! pkg-config --exists openssl 2>/dev/null; then
  echo "-- 48-secure: OpenSSL headers missing: apt-get install libssl-dev pkg-config"
  timeout 600 apt-get install -y -q libssl-dev pkg-config >/dev/null \
    || { apt-get update -q >/dev/null && timeout 600 apt-get install -y -q libssl-dev pkg-config >/dev/null; } \
    || { echo "48-secure: FAILED: cannot install libssl-dev (needed by --features secure)" >&2; exit 1; }
fi
rz_setup_secure
export ROS_DOMAIN_ID="${RZ_TEST_DOMAIN_ID:-$(( 10 + $$ % 80 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RUST_BACKTRACE=0
unset ROS_SECURITY_ENABLE ROS_SECURITY_STRATEGY ROS_SECURITY_KEYSTORE ROS_SECURITY_ENCLAVE_OVERRIDE
D="$ROS_DOMAIN_ID"
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-secure.XXXXXX")"
trap 'rz_stop_all 3' EXIT
LIMIT="${RZ_SECURE_LIMIT_S:-60}"
fail() { echo "48-secure: FAILED: $*" >&2; for f in "$RZ_LOG"/*.err; do [ -e "$f" ] || continue; echo "--- $f" >&2; tail -n 15 "$f" >&2; done; exit 1; }
echo "-- 48-secure: domains $D..$(( D + 5 )), logs $RZ_LOG"
# A plain probe of our own (a concurrent secure build may have left target/debug secure).
PLAIN="$RZ_LOG/plain-bin"; mkdir -p "$PLAIN"
PLAIN_BINS=(rz_bench_node rz_agent rz)
cp "${PLAIN_BINS[@]/#/$RZ_BIN/}" "$PLAIN/"
if grep -q -a "DDS:Auth:PKI-DH" "${PLAIN_BINS[@]/#/$PLAIN/}"; then
  (timeout --kill-after=10 1200 cargo build -q -p rz_node --bins) && cp "${PLAIN_BINS[@]/#/$RZ_BIN/}" "$PLAIN/"
  ! grep -q -a "DDS:Auth:PKI-DH" "${PLAIN_BINS[@]/#/$PLAIN/}" || fail "no plain build of rz_node to test with"
fi
KS="$RZ_LOG/keystore"; ROGUE="$RZ_LOG/rogue"; BAD="$RZ_LOG/bad"
bash launch_scripts/make_keystore.sh "$KS" /ci/agent /ci/bench 2> "$RZ_LOG/keystore.log" || fail "make_keystore.sh"
bash launch_scripts/make_keystore.sh "$ROGUE" /ci/bench 2>> "$RZ_LOG/keystore.log" || fail "make_keystore.sh (rogue)"
S="$RZ_SECURE_BIN"

# 1. Refusals.
refuse() {  # refuse NAME EXPECTED-TEXT CMD...: CMD must exit non-zero and say EXPECTED-TEXT.
  local name="$1" want="$2" rc=0; shift 2
  ( "$@" ) > "$RZ_LOG/refuse_$name.out" 2> "$RZ_LOG/refuse_$name.err" || rc=$?
  [ "$rc" != 0 ] && [ "$rc" != 124 ] || fail "refusal $name: exit $rc"
  grep -qF "$want" "$RZ_LOG/refuse_$name.err" || fail "refusal $name: no '$want' in $(head -c 400 "$RZ_LOG/refuse_$name.err")"
  echo "refused ($name): $(grep -m1 'DDS Security' "$RZ_LOG/refuse_$name.err" | cut -c1-200)"
}
mkdir -p "$BAD/enclaves"
for e in cert_ca perm_ca perm_subject governance; do cp -r "$KS/enclaves/ci/bench" "$BAD/enclaves/$e"; done
cp "$ROGUE/enclaves/ci/bench/cert.pem" "$ROGUE/enclaves/ci/bench/key.pem" "$BAD/enclaves/cert_ca/"
cp "$ROGUE/enclaves/ci/bench/permissions.p7s" "$BAD/enclaves/perm_ca/"
cp "$KS/enclaves/ci/agent/permissions.p7s" "$BAD/enclaves/perm_subject/"
sed -i 's/<rtps_protection_kind>ENCRYPT/<rtps_protection_kind>NONE/' "$BAD/enclaves/governance/governance.p7s"
bench1=(--count 1 --wait-s 2)
refuse plain_build "built without DDS Security" env ROS_SECURITY_ENABLE=true timeout 30 "$PLAIN/rz_bench_node" "${bench1[@]}"
refuse plain_build_agent "built without DDS Security" env ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Permissive \
  timeout 30 "$PLAIN/rz_agent" --checkpoint untrained:4:d2
refuse missing "Enforce: refusing to start" rz_secured "$KS" "$D" env ROS_SECURITY_ENCLAVE_OVERRIDE=/ci/nobody \
  timeout 30 "$S/rz_bench_node" "${bench1[@]}"
for e in cert_ca:"does not verify against identity CA" perm_ca:"Signature verification failure" \
         perm_subject:"not found in the permissions document" governance:"does not match actual content"; do
  refuse "${e%%:*}" "${e#*:}" rz_secured "$BAD" "$D" env ROS_SECURITY_ENCLAVE_OVERRIDE="/${e%%:*}" \
    timeout 30 "$S/rz_bench_node" "${bench1[@]}"
done

# 2. A secured agent and probe, three intruders, and a plain control.
NS=/sec_$$
rz_start agent rz_secured "$KS" "$D" timeout --kill-after=5 "$LIMIT" "$S/rz_agent" --checkpoint untrained:4:d2 \
  --num-simulations 8 --deadline-ms 1000 --ros-args -r "__ns:=$NS" --enclave /ci/agent
rz_start legit rz_secured "$KS" "$D" env ROS_SECURITY_ENCLAVE_OVERRIDE=/ci/bench \
  timeout --kill-after=5 "$LIMIT" "$S/rz_bench_node" --ns "$NS" --rate-hz 40 --duration-s 10 --window-s 10
rz_start observer env ROS_DOMAIN_ID="$D" timeout --kill-after=5 "$LIMIT" "$RZ_PYTHON" rz_node/tests/ros/observer.py \
  "$NS" "$RZ_LOG/observer.json" 13
sleep 2
# Discovery is encrypted too: a plain `rz topic list` sees none of the agent's topics, one with
# credentials does (its handshakes with four participants can take several seconds under load:
# it waits up to 25 s, returning once the agent's diagnostics are discovered).
rz_start list_plain env ROS_DOMAIN_ID="$D" timeout --kill-after=5 30 "$PLAIN/rz" topic list --wait-s 4
rz_start list_secure rz_secured "$KS" "$D" env ROS_SECURITY_ENCLAVE_OVERRIDE=/ci/bench \
  timeout --kill-after=5 40 "$S/rz" topic list --wait-s 25 --until "$NS/diagnostics"
probe=(--ns "$NS" --rate-hz 40 --duration-s 6 --window-s 6 --wait-s 0)
rz_start plain env ROS_DOMAIN_ID="$D" timeout --kill-after=5 "$LIMIT" "$PLAIN/rz_bench_node" "${probe[@]}"
rz_start rogue rz_secured "$ROGUE" "$D" env ROS_SECURITY_ENCLAVE_OVERRIDE=/ci/bench \
  timeout --kill-after=5 "$LIMIT" "$S/rz_bench_node" "${probe[@]}"
for n in legit plain rogue observer list_plain list_secure; do wait "$(rz_pid "$n")" || fail "$n exit $?"; done
# (The intruders' own endpoints are visible to each other; diagnostics and search_info are
# the agent's alone.)
echo "rz topic list, plain: $(grep "^$NS/" "$RZ_LOG/list_plain.out" | cut -d' ' -f1 | tr '\n' ' ');" \
  "with credentials: $(grep "^$NS/" "$RZ_LOG/list_secure.out" | cut -d' ' -f1 | tr '\n' ' ')"
! grep -qE "^$NS/(diagnostics|search_info) " "$RZ_LOG/list_plain.out" || fail "a plain participant discovered the agent's topics"
grep -q "^$NS/diagnostics " "$RZ_LOG/list_secure.out" || fail "the credentialed lister did not discover $NS/diagnostics"
rz_stop agent 5
# The control: the same plain probe against a plain agent.
rz_start agent_plain env ROS_DOMAIN_ID=$(( D + 1 )) timeout --kill-after=5 "$LIMIT" "$PLAIN/rz_agent" \
  --checkpoint untrained:4:d2 --num-simulations 8 --deadline-ms 1000 --ros-args -r "__ns:=$NS"
sleep 1
ROS_DOMAIN_ID=$(( D + 1 )) timeout --kill-after=5 "$LIMIT" "$PLAIN/rz_bench_node" "${probe[@]}" \
  > "$RZ_LOG/control.out" 2> "$RZ_LOG/control.err" || fail "control probe"
rz_stop agent_plain 5
"$RZ_PYTHON" - "$RZ_LOG" <<'PYEOF' || fail "intruder assertions"
import json, os, sys
log = sys.argv[1]
last = lambda n, k: json.loads([l for l in open(os.path.join(log, n + ".out")) if f'"{k}"' in l][-1])
ag, legit = last("agent", "rz_agent"), last("legit", "rz_bench_node")
plain, rogue, ctl = last("plain", "rz_bench_node"), last("rogue", "rz_bench_node"), last("control", "rz_bench_node")
ob = json.load(open(os.path.join(log, "observer.json")))
keys = ("sent", "answered", "received", "lost")
for n, s in (("legit (secured)", legit), ("plain intruder", plain), ("other-CA intruder", rogue), ("control (plain agent)", ctl)):
    print(n, {k: s[k] for k in keys})
print("rclpy intruder", {k: ob[k] for k in ("actions", "perturbations")})
print("agent", {k: ag[k] for k in ("observations", "actions", "writers_seen", "unexpected_publishers", "rejected")})
assert legit["sent"] > 100 and legit["answered"] == legit["sent"] and legit["lost"] == 0, "secured round trips lost"
for n, s in (("plain", plain), ("other-CA", rogue)):
    assert s["sent"] > 100, f"the {n} intruder published nothing"
    assert s["received"] == 0 and s["answered"] == 0, f"the {n} intruder read the agent's actions"
assert ob["actions"] == 0, "the rclpy intruder read the agent's actions"
assert ag["observations"] == legit["sent"], "the agent took observations from an intruder"
assert ag["writers_seen"] == 1 and ag["actions"] == ag["observations"]
assert ctl["answered"] > 100 and ctl["received"] >= ctl["answered"], "control: the plain probe is not answered by a plain agent"
print("intruders ok")
PYEOF

# 3. The drill, plain and --secure: same seed and clean schedule, no deadline fallback.
drill=(--no-setup --episodes 3 --schedule "clean:0-600" --num-simulations 16 --deadline-ms 1000 --seed 3 --timeout-s 120)
ROS_DOMAIN_ID=$(( D + 3 )) timeout --kill-after=10 150 bash launch_scripts/drill "${drill[@]}" --log-dir "$RZ_LOG/drill_plain" \
  > "$RZ_LOG/drill_plain.out" 2> "$RZ_LOG/drill_plain.err" || fail "plain drill: $(tail -n 12 "$RZ_LOG/drill_plain.out")"
ROS_DOMAIN_ID=$(( D + 4 )) timeout --kill-after=10 150 bash launch_scripts/drill "${drill[@]}" --secure \
  --secure-domain $(( D + 5 )) --log-dir "$RZ_LOG/drill_secure" > "$RZ_LOG/drill_secure.out" 2> "$RZ_LOG/drill_secure.err" \
  || fail "secure drill: $(tail -n 12 "$RZ_LOG/drill_secure.out")"
"$RZ_PYTHON" - "$RZ_LOG" <<'PYEOF' || fail "drill assertions"
import json, os, sys
log = sys.argv[1]
def last(d, n, k):
    return json.loads([l for l in open(os.path.join(log, d, n + ".out")) if f'"{k}"' in l][-1])
p, s = last("drill_plain", "bridge", "rz_sim_bridge"), last("drill_secure", "bridge", "rz_sim_bridge")
r = last("drill_secure", "relay", "rz_relay")
print("plain drill returns", p["returns"], f"{p['steps_per_s']} steps/s")
print("secure drill returns", s["returns"], f"{s['steps_per_s']} steps/s")
print("relay", r)
assert p["status"] == s["status"] == "ok" and p["episodes"] == s["episodes"] == 3
assert p["returns"] == s["returns"], "the secured drill returned differently"
assert r["secure"] and r["observations"] == s["steps"] and r["actions"] == s["steps"]
for n in ("agent", "attacker", "relay"):
    err = open(os.path.join(log, "drill_secure", n + ".err")).read()
    assert "DDS Security on:" in err, f"{n} ran without DDS Security"
ag = last("drill_secure", "agent", "rz_agent")
assert ag["fallback_actions"] == 0 and ag["actions"] == s["steps"]
print("drills ok")
PYEOF
grep -F "secure:" "$RZ_LOG/drill_secure.out" || true

# 4. Fast DDS from pip (rclpy): no security plugins.
rc=0
ROS_DOMAIN_ID=$(( D + 2 )) ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce ROS_SECURITY_KEYSTORE="$KS" \
  timeout 60 "$RZ_PYTHON" -c '
import sys, rclpy
rclpy.init(args=sys.argv)
try:
    rclpy.create_node("rz_secure_probe")
except Exception as e:
    print(e); sys.exit(3)
print("rclpy created a secured node"); sys.exit(0)' --ros-args --enclave /ci/bench > "$RZ_LOG/fastdds.out" 2> "$RZ_LOG/fastdds.err" || rc=$?
echo "fastdds: $(head -n 2 "$RZ_LOG/fastdds.out" | tr '\n' ' ')"
[ "$rc" = 3 ] && grep -q "doesn't have the security libraries" "$RZ_LOG/fastdds.out" \
  || fail "rclpy with an enclave: exit $rc, expected Fast DDS's 'no security libraries' (if it now works, update README.md's Secure graph)"
trap - EXIT
echo "48-secure: passed"
