#!/usr/bin/env bash
# results/baselines: issue 29's model-free baselines — vanilla PPO and ATLA-PPO (PPO alternating
# with a PPO observation adversary, rz_core::atla) — trained by `rz_train baseline` and judged by
# `rz_train robustness` with an adaptive portfolio (PPO seeds x 2 settings, DDPG, corners of the
# eps-box). An ATLA agent's seen row is its own final training adversary. The white-box mad
# needs a MuZero agent's networks: the reports list it as left out. TASK picks the protocol:
# - pendulum (default): eps 0.2 raw (results/robust_pendulum_100k's), 100k agent env steps,
#   seeds 0-3; results/robust_protocols' portfolio (3 PPO seeds x 2 settings, DDPG, all 8
#   corners; 50k steps per learned attacker; 50 episodes). About 1 min per agent and 3 min per
#   report on one core.
# - hopper: Hopper-v5 at eps 0.075 std (the agent's running normaliser during training, its
#   frozen one when judged), 300k agent env steps (ATLA: as many adversary steps beside them),
#   seeds 0-2, the agent's learning rate 3e-4 (scripts/configs/baseline_mujoco.json);
#   results/defenses_hopper's portfolio (2 PPO seeds x 2 settings, DDPG, 16 random corners;
#   50k steps each; 10 episodes). About 15 min per ATLA agent and 15 min per report.
# A rerun skips what is done.
#   bash scripts/reproduce_baselines.sh
#   TASK=hopper SEEDS="0" ALGOS="atla-ppo" bash scripts/reproduce_baselines.sh
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib.sh
rz_build -p rz_train
B="${RZ_BIN:-$RZ_TRAIN}"
OUT=results/baselines
RUNS="${RUNS:-runs/baselines}"
ALGOS="${ALGOS:-ppo atla-ppo}"
case "${TASK:-pendulum}" in
  pendulum)
    ENV=pendulum NAME=pendulum EPS=0.2 UNIT=raw STEPS=100000 SEEDS="${SEEDS:-0 1 2 3}"
    CONFIG=() JUDGE=(--episodes 50 --ppo-seeds 3) ;;
  hopper)
    rz_venv
    # shellcheck source=../sim_bridge/env.sh
    source sim_bridge/env.sh
    export RZ_PYTHON
    ENV=gym:Hopper-v5 NAME=hopper EPS=0.075 UNIT=std STEPS=300000 SEEDS="${SEEDS:-0 1 2}"
    CONFIG=(--config scripts/configs/baseline_mujoco.json)
    JUDGE=(--episodes 10 --ppo-seeds 2 --corners 16 --corner-episodes 2) ;;
  *) echo "TASK is pendulum or hopper" >&2; exit 2 ;;
esac
mkdir -p "$OUT" "$RUNS"
for algo in $ALGOS; do
  for seed in $SEEDS; do
    name="${algo}_${NAME}_seed${seed}"
    run="$RUNS/$name" dest="$OUT/$name"
    if [ ! -f "$run/eval.json" ]; then
      rm -rf "$run"
      eps_flag=(); [ "$algo" = ppo ] || eps_flag=(--eps "$EPS" --eps-unit "$UNIT")
      echo "== train $name"
      "$B" baseline --env "$ENV" --algo "$algo" "${eps_flag[@]}" "${CONFIG[@]}" --env-steps "$STEPS" \
        --seed "$seed" --out "$run" 2> "$RUNS/$name.train.log"
    fi
    mkdir -p "$dest/agent"
    cp "$run"/{baseline.json,actor.bpk,metrics.jsonl,eval.json} "$dest/agent/"
    seen=()
    if [ -d "$run/adversary" ]; then
      rm -rf "$dest/agent/adversary" && cp -r "$run/adversary" "$dest/agent/adversary"
      seen=(--seen "$dest/agent/adversary")
    fi
    [ ! -f "$dest/report/report.json" ] || continue
    echo "== judge $name"
    "$B" robustness --checkpoint "$dest/agent" --eps "$EPS" --eps-unit "$UNIT" --out "$dest/report" \
      "${seen[@]}" --seed 12345 --adv-steps 50000 --adv-seed 0 --ppo-settings default,entropy \
      "${JUDGE[@]}" > "$RUNS/$name.judge.log" 2>&1
  done
done
python3 scripts/summarize_baselines.py "$OUT" > "$OUT/README.md"
cat "$OUT/README.md"
