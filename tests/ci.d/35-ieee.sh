#!/usr/bin/env bash
# CI suite: the IEEE volt-var scripts still run (their environments are tested by pytest in
# 30-sim-bridge.sh). Smoke runs, into a temp dir: scripts/ieee_baselines.py on 2 episodes per
# system and scripts/bench_ieee_envs.py on 1 episode of 13/34-bus; both JSON files must parse
# and hold every requested system. Never overwrites results/. Bounded in time.
set -euo pipefail
cd "$(dirname "$0")/../.."
LIMIT_S="${RZ_IEEE_SMOKE_LIMIT_S:-300}"
fail() { echo "35-ieee: FAILED: $*" >&2; exit 1; }

timeout --kill-after=10 "${RZ_SETUP_LIMIT_S:-900}" bash sim_bridge/setup_venv.sh > /dev/null \
  || fail "sim_bridge/setup_venv.sh"
# shellcheck source=../../sim_bridge/env.sh
source sim_bridge/env.sh
OUT="$(mktemp -d "${TMPDIR:-/tmp}/rz-ieee-smoke.XXXXXX")"
trap 'rm -rf "$OUT"' EXIT

echo "-- scripts/ieee_baselines.py (2 episodes per system)"
timeout --kill-after=10 "$LIMIT_S" "$RZ_PYTHON" scripts/ieee_baselines.py --max-episodes 2 \
  --out "$OUT/baselines" || fail "ieee_baselines.py"
echo "-- scripts/bench_ieee_envs.py (1 episode, 13Bus,34Bus)"
timeout --kill-after=10 "$LIMIT_S" "$RZ_PYTHON" scripts/bench_ieee_envs.py --episodes 1 \
  --systems 13Bus,34Bus --out "$OUT/bench.json" || fail "bench_ieee_envs.py"
"$RZ_PYTHON" - "$OUT" <<'PYEOF' || fail "output checks"
import json, math, sys
out = sys.argv[1]
b = json.load(open(f"{out}/baselines/baselines.json"))
assert set(b["systems"]) == {"13Bus", "34Bus", "123Bus", "8500Node"}, b["systems"].keys()
assert b["systems"]["8500Node"]["substitute_load_shapes"] is True
for s, r in b["systems"].items():
    for p, x in r["policies"].items():
        assert x["episodes"] == 2 and all(math.isfinite(v) for v in x["returns"]), (s, p)
assert "SUBSTITUTE" in open(f"{out}/baselines/README.md").read()
j = json.load(open(f"{out}/bench.json"))
assert set(j["systems"]) == {"13Bus", "34Bus"} and all(v["steps"] == 24 for v in j["systems"].values())
print("35-ieee: outputs ok")
PYEOF
echo "35-ieee: passed"
