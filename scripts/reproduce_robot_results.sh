#!/usr/bin/env bash
# Reproduces results/robots/: S-MuZero on gymnasium robots hosted by rz_gym workers (issue 27),
# the gymnasium recipe of TrainConfig::for_spec (K 20, 50 simulations, running observation
# normalisation) with scripts/configs/robots.json (a metrics line and a 5-episode greedy eval
# every 10,000 env steps). ENVS="Hopper-v5 HalfCheetah-v5" SEEDS="0 1 2" STEPS=300000 by default;
# a recipe variant: CONFIG=scripts/configs/robots_upd05.json TAG=_upd05 (run names get the tag);
# another algorithm: ALGO=robustzero ALGO_ARGS="--adversary ppo:DIR --eps 0.075 --eps-unit std"
# (run names start with the algorithm); an env id with a module or namespace
# (ENVS=rz_voltvar:rz/IEEE34-v0) names its runs by the part after the last ':' or '/'.
# A run folder that exists is continued with --resume (a session that ends mid-run loses at
# most the last 10,000 steps; the gymnasium episodes in progress restart). Each finished run is
# evaluated greedily over 10 episodes (seed 12345); results/robots/README.md is rebuilt.
set -euo pipefail
source "$(dirname "$0")/lib.sh"  # RZ_CACHE, CARGO_TARGET_DIR, RZ_TRAIN, rz_build
rz_build -p rz_train
bash sim_bridge/setup_venv.sh >/dev/null
# shellcheck source=../sim_bridge/env.sh
source sim_bridge/env.sh
export RZ_PYTHON
BIN="$RZ_TRAIN"
RUNS="${RUNS:-runs/robots}"
OUT=results/robots
SEEDS="${SEEDS:-0 1 2}"
ENVS="${ENVS:-Hopper-v5 HalfCheetah-v5}"
STEPS="${STEPS:-300000}"
CONFIG="${CONFIG:-scripts/configs/robots.json}"   # a recipe variant: CONFIG=... TAG=_name
TAG="${TAG:-}"
ALGO="${ALGO:-smuzero}"
read -r -a algo_args <<< "${ALGO_ARGS:-}"
mkdir -p "$RUNS" "$OUT"
for env in $ENVS; do
  for seed in $SEEDS; do
    short="${env##*[:/]}"  # rz_voltvar:rz/IEEE34-v0 -> IEEE34-v0
    name="${ALGO}_${short}${TAG}_seed${seed}"
    run="$RUNS/$name"
    if [ -f "$run/checkpoint/state.json" ]; then
      echo "== continue $env seed $seed"
      /usr/bin/time -f "%e s wall" "$BIN" train --resume "$run"
    else
      rm -rf "$run"
      echo "== train $env seed $seed ($STEPS steps)"
      /usr/bin/time -f "%e s wall" "$BIN" train --env "gym:$env" --algo "$ALGO" --env-steps "$STEPS" \
        --seed "$seed" --config "$CONFIG" --out "$run" ${algo_args[@]+"${algo_args[@]}"}
    fi
    echo "== eval $env seed $seed"
    "$BIN" eval --checkpoint "$run" --episodes 10 --seed 12345 --json "$OUT/${name}_eval.json"
    cp "$run/metrics.jsonl" "$OUT/${name}_metrics.jsonl"
    cp "$run/config.json" "$OUT/${name}_config.json"
    cp "$run/learning_curve.png" "$OUT/${name}_learning_curve.png"
  done
done
python3 scripts/summarize_robots.py "$OUT" scripts/reproduce_robot_results.sh > "$OUT/README.md"
cat "$OUT/README.md"
