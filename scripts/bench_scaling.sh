#!/usr/bin/env bash
# Scaling curves of issue 32 (BENCHMARKS.md, "Scaling"): `rz_train bench --sweep` (search
# against batch, simulations for each root rule and latent; learner against batch on one
# thread and on two, and latent) into results/bench/scaling/sweep.json, then rz_agent's round
# trip against simulations for each root rule (rz_node/tests/ros/bench.sh, part scaling) into
# results/bench/scaling/node.jsonl. Run it on an otherwise idle machine.
#   bash scripts/bench_scaling.sh [SLICE_S]      # seconds per sweep point (default 2)
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # RZ_CACHE, CARGO_TARGET_DIR, RZ_TRAIN, rz_build
rz_build -p rz_train -p rz_node
mkdir -p results/bench/scaling
"$RZ_TRAIN" bench --sweep --slice-s "${1:-2}" --json results/bench/scaling/sweep.json > /dev/null
RZ_BIN="$RZ_BIN_DIR" RZ_BENCH_PARTS=scaling bash rz_node/tests/ros/bench.sh 1000 \
  | grep '^{' > results/bench/scaling/node.jsonl
# The BENCHMARKS.md tables, from the JSON.
python3 - <<'PY'
import json, pathlib
d = json.loads(pathlib.Path("results/bench/scaling/sweep.json").read_text())
def table(title, key, xname, fmt="{:,.0f}"):
    pts = d[key]
    print(f"\n{title}\n\n| {xname} | " + " | ".join(str(p["x"]) for p in pts) + " |")
    print("|---|" + "---|" * len(pts))
    print("| rate | " + " | ".join(fmt.format(p["rate"]) for p in pts) + " |")
table("Simulations/s against trees per call (50 sims, latent 128):", "sims_per_s_by_batch", "batch")
table("Simulations/s against the budget, pUCT (batch 1):", "sims_per_s_by_simulations_puct", "simulations")
table("Simulations/s against the budget, Gumbel (batch 1):", "sims_per_s_by_simulations_gumbel", "simulations")
table("Simulations/s against latent width (batch 1, 50 sims):", "sims_per_s_by_latent", "latent")
table("Learner updates/s against batch, one thread:", "learner_updates_per_s_by_batch", "batch", "{:.1f}")
table("Learner updates/s against batch, split over two threads:", "learner_updates_per_s_by_batch_2threads", "batch", "{:.1f}")
table("Learner updates/s against latent width (batch 256):", "learner_updates_per_s_by_latent", "latent", "{:.1f}")
print("\n| root | simulations | round trip p50 ms | p99 ms | agent p50 ms | searched / answers |\n|---|---|---|---|---|---|")
for line in pathlib.Path("results/bench/scaling/node.jsonl").read_text().splitlines():
    r = json.loads(line)
    b, a = r["bench"], r["agent"]
    print(f"| {r['root']} | {r['simulations']} | {b['rtt_p50_ms']:.2f} | {b['rtt_p99_ms']:.2f} | "
          f"{b['agent_p50_ms']:.2f} | {a['search_actions']:,} / {a['actions']:,} |")
PY
