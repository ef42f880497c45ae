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
# - cartpole: eps 0.2 raw in training (the paper's), judged at 0.2 and at the separating 0.05
#   (results/robust_protocols' choice), 50k agent env steps, seeds 0-4, that folder's portfolio
#   (3 PPO seeds x 2 settings, DDPG, all 16 corners; 50k steps each; 50 episodes).
# - hopper: Hopper-v5 at eps 0.075 std (the agent's running normaliser during training, its
#   frozen one when judged), 300k agent env steps (ATLA: as many adversary steps beside them),
#   seeds 0-2, the agent's learning rate 3e-4 (scripts/configs/baseline_mujoco.json);
#   results/defenses_hopper's portfolio (2 PPO seeds x 2 settings, DDPG, 16 random corners;
#   50k steps each; 10 episodes). About 15 min per ATLA agent and 15 min per report.
# ALGOS: ppo, atla-ppo (the adversary at the full eps from the first step) and atla-ppo-ramp
# (eps grows linearly from 0 over the first half of the budget, SA-PPO's schedule: the config key
# eps_ramp_steps, merged into the task's config). TRAIN_EPS=E trains the ATLA agents at E instead
# of the task's eps (their names get -epsE; the judge's budgets stay the task's). A rerun skips
# what is done.
#   bash scripts/reproduce_baselines.sh
#   TASK=hopper SEEDS="0" ALGOS="atla-ppo" bash scripts/reproduce_baselines.sh
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib.sh
rz_build -p rz_train
B="${RZ_BIN:-$RZ_TRAIN}"
OUT=results/baselines
RUNS="${RUNS:-runs/baselines}"
ALGOS="${ALGOS:-ppo atla-ppo atla-ppo-ramp}"
case "${TASK:-pendulum}" in
  pendulum)
    ENV=pendulum NAME=pendulum EPS=0.2 UNIT=raw STEPS=100000 SEEDS="${SEEDS:-0 1 2 3}"
    CONFIG=() JUDGE=(--eps 0.2 --episodes 50 --ppo-seeds 3) ;;
  cartpole)
    ENV=cartpole NAME=cartpole EPS=0.2 UNIT=raw STEPS=50000 SEEDS="${SEEDS:-0 1 2 3 4}"
    CONFIG=() JUDGE=(--eps 0.2,0.05 --episodes 50 --ppo-seeds 3) ;;
  hopper)
    rz_venv
    # shellcheck source=../sim_bridge/env.sh
    source sim_bridge/env.sh
    export RZ_PYTHON
    ENV=gym:Hopper-v5 NAME=hopper EPS=0.075 UNIT=std STEPS=300000 SEEDS="${SEEDS:-0 1 2}"
    CONFIG=(--config scripts/configs/baseline_mujoco.json)
    JUDGE=(--eps 0.075 --episodes 10 --ppo-seeds 2 --corners 16 --corner-episodes 2) ;;
  *) echo "TASK is pendulum, cartpole or hopper" >&2; exit 2 ;;
esac
mkdir -p "$OUT" "$RUNS"
for algo in $ALGOS; do
  for seed in $SEEDS; do
    train_eps="$EPS" tag=""
    if [ -n "${TRAIN_EPS:-}" ] && [ "$algo" != ppo ]; then train_eps="$TRAIN_EPS" tag="-eps$TRAIN_EPS"; fi
    name="${algo}${tag}_${NAME}_seed${seed}"
    run="$RUNS/$name" dest="$OUT/$name"
    if [ ! -f "$run/eval.json" ]; then
      rm -rf "$run"
      eps_flag=(); [ "$algo" = ppo ] || eps_flag=(--eps "$train_eps" --eps-unit "$UNIT")
      config=("${CONFIG[@]}")
      if [ "$algo" = atla-ppo-ramp ]; then
        mkdir -p "$RUNS/configs"
        config=(--config "$RUNS/configs/${name}.json")
        python3 - "${CONFIG[@]:1}" "$STEPS" > "$RUNS/configs/${name}.json" <<'PYEOF'
import json, sys
*base, steps = sys.argv[1:]
cfg = json.load(open(base[0])) if base else {}
cfg["eps_ramp_steps"] = int(steps) // 2
print(json.dumps(cfg))
PYEOF
      fi
      echo "== train $name"
      "$B" baseline --env "$ENV" --algo "${algo%-ramp}" "${eps_flag[@]}" "${config[@]}" \
        --env-steps "$STEPS" --seed "$seed" --out "$run" 2> "$RUNS/$name.train.log"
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
    "$B" robustness --checkpoint "$dest/agent" --eps-unit "$UNIT" --out "$dest/report" \
      "${seen[@]}" --seed 12345 --adv-steps 50000 --adv-seed 0 --ppo-settings default,entropy \
      "${JUDGE[@]}" > "$RUNS/$name.judge.log" 2>&1
  done
done
python3 scripts/summarize_baselines.py "$OUT" > "$OUT/README.md"
cat "$OUT/README.md"
