#!/usr/bin/env bash
# Runs `rz_train bench` for the default network (latent 128, flex), the popular Python
# reference's Pendulum size (latent and heads 256, flex) and the ndarray backend (latent 128),
# writing results/bench/*.json and printing the BENCHMARKS.md table from them.
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # RZ_CACHE, CARGO_TARGET_DIR, RZ_TRAIN, rz_build
cargo build -p rz_train
B="$RZ_TRAIN"
mkdir -p results/bench
"$B" bench --latent 128 --json results/bench/flex_latent128.json > /dev/null
"$B" bench --latent 256 --json results/bench/flex_latent256.json > /dev/null
if [ "${SKIP_NDARRAY:-0}" != 1 ]; then
  CARGO_TARGET_DIR="$RZ_CACHE/target-ndarray" cargo build -p rz_train --features ndarray
  "$RZ_CACHE/target-ndarray/debug/rz_train" bench --backend ndarray --latent 128 --json results/bench/ndarray_latent128.json > /dev/null
fi
python3 - <<'PY'
import json, pathlib
rows = sorted(pathlib.Path("results/bench").glob("*_latent*.json"))  # this script's reports only
print("| backend | latent/hidden | sims/s batch 1 | sims/s batch 16 | self-play steps/s | learner updates/s "
      "| with target-net bootstrap | recurrent fwd µs b1 | b16 |")
print("|---|---|---|---|---|---|---|---|---|")
for p in rows:
    r = json.loads(p.read_text())
    tn = r.get("learner_updates_per_s_target_net")  # absent from reports before issue 27's option
    tn = "–" if tn is None else f"{tn:.1f}"
    print(f"| {r['backend']} | {r['latent']}/{r['hidden']} | {r['mcts_sims_per_s_batch1']:,.0f} | {r['mcts_sims_per_s_batch16']:,.0f} | "
          f"{r['selfplay_env_steps_per_s']:,.0f} | {r['learner_updates_per_s']:.1f} | {tn} | "
          f"{r['net_forward_us_batch1']:.1f} | {r['net_forward_us_batch16']:.1f} |")
PY
