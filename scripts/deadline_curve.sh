#!/usr/bin/env bash
# results/efficiency/deadline: the CartPole drill's return against rz_agent's deadline (issue 32).
# The committed checkpoint (assets/cartpole_smuzero), lockstep bridge, no attack, 5 episodes,
# 50 simulations with anytime search (the node's default), each root rule at deadlines 0.5, 1,
# 2 and 5 ms; per setting the bridge's and the agent's exit summaries (returns, searched and
# fallback answers, simulations p50, searches stopped at the deadline) go to
# results/efficiency/deadline/<root>_<ms>ms.json. Run it on an otherwise idle machine: the
# deadline is wall-clock.
#   bash scripts/deadline_curve.sh
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib.sh
OUT=results/efficiency/deadline
mkdir -p "$OUT" runs/deadline
setup=()
for root in puct gumbel; do
  for ms in 0.5 1 2 5; do
    log="runs/deadline/${root}_${ms}ms"
    rm -rf "$log"
    launch_scripts/drill "${setup[@]}" --schedule "clean:0-600" --episodes 5 --num-simulations 50 \
      --deadline-ms "$ms" --search-root "$root" --log-dir "$log" > "$log.summary" 2>&1 \
      || { echo "drill $root $ms ms failed: $log.summary" >&2; exit 1; }
    # The first drill built everything; the others reuse it.
    setup=(--no-setup)
    export RZ_BIN="${RZ_BIN:-$CARGO_TARGET_DIR/debug}"
    python3 - "$log" "$OUT/${root}_${ms}ms.json" "$root" "$ms" <<'PY'
import json, sys
log, out, root, ms = sys.argv[1:]
def last(name, key):
    lines = [l for l in open(f"{log}/{name}.out") if f'"{key}"' in l]
    return json.loads(lines[-1])
b, a = last("bridge", "rz_sim_bridge"), last("agent", "rz_agent")
json.dump({"root": root, "deadline_ms": float(ms), "returns": b["returns"],
           "bridge_status": b["status"],
           "agent": {k: a.get(k) for k in ("observations", "actions", "search_actions",
                     "fallback_actions", "deadline_misses", "truncated_searches",
                     "simulations_p50", "latency_p50_ms", "latency_p99_ms", "search_root")}},
          open(out, "w"), indent=1)
PY
  done
done
python3 scripts/summarize_efficiency.py results/efficiency
