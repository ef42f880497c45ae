#!/usr/bin/env bash
# results/baselines: issue 29's model-free baselines — vanilla PPO and ATLA-PPO (PPO alternating
# with a PPO observation adversary, rz_core::atla) — trained by `rz_train baseline` and judged by
# `rz_train robustness` with the adaptive portfolio of results/robust_protocols (3 PPO seeds x 2
# settings, DDPG, every corner of the eps-box; 50k steps per learned attacker; 50 episodes per
# row). An ATLA agent's seen row is its own final training adversary. The white-box mad needs a
# MuZero agent's networks: the reports list it as left out.
# Pendulum: eps 0.2 raw (results/robust_pendulum_100k's), 100k agent env steps, seeds 0-3, about
# 1 min per agent and 3 min per report on one core. A rerun skips what is done.
#   bash scripts/reproduce_baselines.sh
#   SEEDS="0" ALGOS="ppo" bash scripts/reproduce_baselines.sh
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib.sh
rz_build -p rz_train
B="${RZ_BIN:-$RZ_TRAIN}"
OUT=results/baselines
RUNS="${RUNS:-runs/baselines}"
SEEDS="${SEEDS:-0 1 2 3}"
ALGOS="${ALGOS:-ppo atla-ppo}"
ENV=pendulum EPS=0.2 STEPS=100000 ADV_STEPS=50000 EPISODES=50
mkdir -p "$OUT" "$RUNS"
for algo in $ALGOS; do
  for seed in $SEEDS; do
    name="${algo}_${ENV}_seed${seed}"
    run="$RUNS/$name" dest="$OUT/$name"
    if [ ! -f "$run/eval.json" ]; then
      rm -rf "$run"
      eps_flag=(); [ "$algo" = ppo ] || eps_flag=(--eps "$EPS")
      echo "== train $name"
      "$B" baseline --env "$ENV" --algo "$algo" "${eps_flag[@]}" --env-steps "$STEPS" \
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
    "$B" robustness --checkpoint "$dest/agent" --eps "$EPS" --out "$dest/report" "${seen[@]}" \
      --episodes "$EPISODES" --seed 12345 --adv-steps "$ADV_STEPS" --adv-seed 0 --ppo-seeds 3 \
      --ppo-settings default,entropy > "$RUNS/$name.judge.log" 2>&1
  done
done
python3 scripts/summarize_baselines.py "$OUT" > "$OUT/README.md"
cat "$OUT/README.md"
