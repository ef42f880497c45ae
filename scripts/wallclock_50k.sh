#!/usr/bin/env bash
# results/efficiency, wall-clock per 50,000 env steps (issue 32): the default CartPole-v1 and
# Pendulum-v1 runs (each task's own defaults, evaluation every 5,000 env steps), seeds 0-2, one
# run at a time on an otherwise idle machine, by two builds of rz_train:
#   wc_base  RZ_BASE_BIN: a release build of the commit before issue 32's work (1f83105)
#   wc_head  RZ_BIN (default: this checkout's release build) with configs/both_cores.json (the
#            learner on 2 threads, Reanalyse beside it; the defaults of the runs' day)
#   RZ_BASE_BIN=/path/to/old/rz_train bash scripts/wallclock_50k.sh [base|head]...
# A run whose metrics are in results/efficiency/<run>/ is skipped; scripts/summarize_efficiency.py
# makes the table.
set -euo pipefail
cd "${RZ_ROOT:-$(dirname "$0")/..}"  # RZ_ROOT: the repo, for a copy of this script run elsewhere
source scripts/lib.sh
rz_build --release -p rz_train
HEAD_BIN="${RZ_BIN:-$CARGO_TARGET_DIR/release/rz_train}"
OUT=results/efficiency
RUNS=runs/efficiency
mkdir -p "$RUNS/logs"
which=("$@")
[ ${#which[@]} -gt 0 ] || which=(base head)
for w in "${which[@]}"; do
  case "$w" in
    base) bin="${RZ_BASE_BIN:?RZ_BASE_BIN: a release rz_train built at 1f83105}"; config=() ;;
    head) bin="$HEAD_BIN"; config=(--config "$OUT/configs/both_cores.json") ;;
    *) echo "unknown build $w (base | head)" >&2; exit 2 ;;
  esac
  for env in cartpole pendulum; do
    for seed in 0 1 2; do
      run="wc_${w}_${env}_seed${seed}"
      [ ! -f "$OUT/$run/metrics.jsonl" ] || continue
      rm -rf "$RUNS/$run"
      "$bin" train --env "$env" --env-steps 50000 --seed "$seed" --out "$RUNS/$run" \
        "${config[@]}" > "$RUNS/logs/$run.log" 2>&1
      mkdir -p "$OUT/$run"
      cp "$RUNS/$run/config.json" "$RUNS/$run/metrics.jsonl" "$OUT/$run/"
    done
  done
done
python3 scripts/summarize_efficiency.py "$OUT"
