#!/usr/bin/env bash
# Reproduces results/core/: Sampled MuZero on CartPole-v1 and Pendulum-v1, 50,000 env steps,
# seeds 0 1 2 (override with SEEDS="..." ENVS="..." STEPS=...), each evaluated greedily over 50
# episodes (seed 12345), plus the learning curves. Run folders go to RUNS (default runs/core).
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # RZ_CACHE, CARGO_TARGET_DIR, RZ_TRAIN, rz_build
rz_build -p rz_train
BIN="$RZ_TRAIN"
RUNS="${RUNS:-runs/core}"
OUT=results/core
SEEDS="${SEEDS:-0 1 2}"
ENVS="${ENVS:-cartpole pendulum}"
STEPS="${STEPS:-50000}"
mkdir -p "$RUNS" "$OUT"
for env in $ENVS; do
  for seed in $SEEDS; do
    run="$RUNS/smuzero_${env}_seed${seed}"
    if [ ! -f "$run/checkpoint/state.json" ] || ! grep -q "\"env_steps\": $STEPS" "$run/checkpoint/state.json"; then
      rm -rf "$run"
      echo "== train $env seed $seed ($STEPS steps)"
      /usr/bin/time -f "%e s wall" "$BIN" train --env "$env" --algo smuzero --env-steps "$STEPS" --seed "$seed" --out "$run"
    fi
    echo "== eval $env seed $seed"
    "$BIN" eval --checkpoint "$run" --episodes 50 --seed 12345 --json "$OUT/smuzero_${env}_seed${seed}_eval.json"
    cp "$run/metrics.jsonl" "$OUT/smuzero_${env}_seed${seed}_metrics.jsonl"
    cp "$run/config.json" "$OUT/smuzero_${env}_seed${seed}_config.json"
    cp "$run/learning_curve.png" "$OUT/smuzero_${env}_seed${seed}_learning_curve.png"
  done
  # shellcheck disable=SC2046
  "$BIN" curves --out "$OUT/smuzero_${env}_curves.png" --title "S-MuZero on $env (greedy eval, 10 episodes per point)" \
    $(for seed in $SEEDS; do echo "$RUNS/smuzero_${env}_seed${seed}"; done)
done
python3 scripts/summarize_evals.py "$OUT" scripts/reproduce_core_results.sh > "$OUT/README.md"
cat "$OUT/README.md"
