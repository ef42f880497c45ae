#!/usr/bin/env bash
# Pendulum search study (issue 2): how much of S-MuZero's Pendulum gap is search budget?
# It measured the recipe that was Pendulum's default until 2026-12-16 (50 simulations, no
# Reanalyse, no uniform root children, subnormals kept: overlay scripts/configs/pendulum_sims50.json)
# and the changes that led to today's default (= the sims200_reanalyse_values_uniform5_ftz overlay).
# Every overlay names each setting whose default has changed since, so it retrains its run as it
# was trained.
#   1. eval-only: the former-default checkpoints (RUNS/sims50_seed<k>, trained at 50 simulations;
#      trained first when an eval below is missing) evaluated greedily at EVAL_SIMS simulations per
#      search (rz_train eval --simulations N; nothing retrained),
#   2. retrained: that recipe with one overlay from scripts/configs/pendulum_<variant>.json
#      (default variants: sims200 = 200 simulations per search in collection and evaluation;
#      density = pUCT prior pi(a) renormalised over the K samples; also selectable:
#      sims200_reanalyse = 200 sims + online Reanalyse of 256 steps per iteration, and
#      sims200_reanalyse_values = the same refreshing root values only,
#      sims200_reanalyse_values_upd05 = that with 0.5 learner updates per env step, not 0.25,
#      sims200_reanalyse_values_uniform5 = sims200_reanalyse_values with 5 of the K = 20 root
#      children of every collection / Reanalyse search drawn uniformly from the torque range,
#      sims200_reanalyse_values_uniform5_ftz = that with flush_denormals on: the same returns,
#      about 4x faster; see BENCHMARKS.md; today's default recipe),
#      50-episode eval.
# Then scripts/summarize_pendulum_search.py writes OUT/README.md from the JSON files.
# Finished runs and evals are kept, so the script can be stopped and rerun.
# Overrides: SEEDS="0 1 2" VARIANTS="sims200 density" EVAL_SIMS="50 100 200 400" STEPS=50000
#            RUNS=runs/pendulum_search OUT=results/core/pendulum_search SKIP_BUILD=1
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # RZ_CACHE, CARGO_TARGET_DIR, RZ_TRAIN, rz_build
rz_build -p rz_train
BIN="$RZ_TRAIN"
SEEDS="${SEEDS:-0 1 2}"
VARIANTS="${VARIANTS:-sims200 density}"
EVAL_SIMS="${EVAL_SIMS:-50 100 200 400}"
STEPS="${STEPS:-50000}"
RUNS="${RUNS:-runs/pendulum_search}"
OUT="${OUT:-results/core/pendulum_search}"
mkdir -p "$RUNS" "$OUT"
finished() { [ -f "$1/checkpoint/state.json" ] && grep -q "\"env_steps\": $STEPS" "$1/checkpoint/state.json"; }
eval_to() { # run json [extra args]
  local run="$1" json="$2"
  shift 2
  [ -f "$json" ] || "$BIN" eval --checkpoint "$run" --episodes 50 --seed 12345 --json "$json" "$@"
}

train_to() { # run overlay
  if ! finished "$1"; then
    rm -rf "$1"
    echo "== train $(basename "$1") ($STEPS steps)"
    /usr/bin/time -f "%e s wall" "$BIN" train --env pendulum --algo smuzero --env-steps "$STEPS" \
      --seed "${1##*_seed}" --config "$2" --out "$1"
  fi
}

for seed in $SEEDS; do
  base="$RUNS/sims50_seed${seed}"
  for n in $EVAL_SIMS; do
    json="$OUT/base_seed${seed}_evalsims${n}_eval.json"
    [ -f "$json" ] && continue
    train_to "$base" scripts/configs/pendulum_sims50.json
    eval_to "$base" "$json" --simulations "$n"
  done
done
for variant in $VARIANTS; do
  overlay="scripts/configs/pendulum_${variant}.json"
  [ -f "$overlay" ] || { echo "no overlay $overlay" >&2; exit 2; }
  for seed in $SEEDS; do
    run="$RUNS/${variant}_seed${seed}"
    train_to "$run" "$overlay"
    eval_to "$run" "$OUT/${variant}_seed${seed}_eval.json"
    cp "$run/metrics.jsonl" "$OUT/${variant}_seed${seed}_metrics.jsonl"
    cp "$run/config.json" "$OUT/${variant}_seed${seed}_config.json"
  done
done
python3 scripts/summarize_pendulum_search.py "$OUT" > "$OUT/README.md"
cat "$OUT/README.md"
