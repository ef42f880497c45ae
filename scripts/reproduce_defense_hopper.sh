#!/usr/bin/env bash
# results/defenses_hopper: the run-time defenses of issue 29 on Hopper-v5, at the literature's
# eps 0.075 in std units (standard deviations of the agent's frozen observation normaliser, per
# dimension: the SA-PPO/ATLA convention). `rz_train robustness` judges each agent bare and with
# each defense; every adversary of the adaptive portfolio (2 PPO seeds x 2 settings, DDPG, mad,
# 16 random corners of the box, and with the filter the white-box stealth search on its
# dynamics) is trained or searched against the agent *as judged* (defense in the loop).
# Agents: the committed assets/hopper_smuzero (S-MuZero seed 1, 300k steps), RobustZero
# (assets/hopper_robustzero, seed 0, and seeds 1-2 when their runs are done; judged bare with
# their training attacker as seen) and, when present,
# the other seeds' run folders of results/robots (runs/robots/smuzero_Hopper-v5_targetnet_seed<k>,
# made by CONFIG=scripts/configs/robots_targetnet.json TAG=_targetnet SEEDS=<k> ENVS=Hopper-v5
# bash scripts/reproduce_robot_results.sh). Two jobs at a time; a rerun skips finished reports
# and reuses every adversary already trained. About 40 min per report on one core, 20 min per
# long attacker.
#   bash scripts/reproduce_defense_hopper.sh
#   RZ_ONLY=seed1_bare bash scripts/reproduce_defense_hopper.sh   # one report
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib.sh
rz_build -p rz_train
rz_venv
# shellcheck source=../sim_bridge/env.sh
source sim_bridge/env.sh
export RZ_PYTHON
B="${RZ_BIN:-$RZ_TRAIN}"
OUT=results/defenses_hopper
LOGS=runs/defenses_hopper_logs
mkdir -p "$LOGS" "$OUT"
jobs_file="$(mktemp)"
# tag:flags (bare: no defense; filter: the bias filter).
PLAN=("bare:" "filter:--filter bias")
# A seed's agent: the committed asset (seed 1), else its finished run (results/robots has its
# final evaluation only once the run is done).
agent_of() {
  if [ "$1" = 1 ]; then echo assets/hopper_smuzero; return; fi
  [ -f "results/robots/smuzero_Hopper-v5_targetnet_seed${1}_eval.json" ] || return 1
  echo "runs/robots/smuzero_Hopper-v5_targetnet_seed${1}"
}
for seed in 1 0 2; do
  agent="$(agent_of $seed)" && [ -f "$agent/checkpoint/state.json" ] \
    || { echo "skip seed $seed: no finished run"; continue; }
  for entry in "${PLAN[@]}"; do
    tag="${entry%%:*}"; flags="${entry#*:}"
    run="seed${seed}_${tag}"
    [ -z "${RZ_ONLY:-}" ] || [ "$RZ_ONLY" = "$run" ] || continue
    out="$OUT/smuzero_hopper_$run"
    [ -n "${RZ_FORCE:-}" ] || [ ! -f "$out/report.json" ] || continue
    echo "$B robustness --checkpoint $agent --eps 0.075 --eps-unit std --out $out $flags \
--episodes 10 --seed 12345 --adv-steps 50000 --adv-seed 0 --ppo-seeds 2 \
--ppo-settings default,entropy --corners 16 --corner-episodes 2 > $LOGS/$run.log 2>&1" >> "$jobs_file"
  done
done
# RobustZero, bare, with the same portfolio and its training attacker (the seed-1 S-MuZero's
# ppo-default-s1 above) as its seen row: seed 0 is assets/hopper_robustzero, seeds 1 and 2 their
# finished runs of results/robots (ALGO=robustzero ... SEEDS=<k>, see results/robots/README.md).
# After the jobs above, which train that attacker.
RZ_SEEN="$OUT/smuzero_hopper_seed1_bare/eps0.075/adversaries/ppo-default-s1"
rz_jobs="$(mktemp)"
robustzero_of() {
  if [ "$1" = 0 ]; then echo assets/hopper_robustzero; return; fi
  # Its weights, committed beside its report once judged (scripts/export_asset.sh's files).
  if [ -f "$OUT/robustzero_hopper_seed${1}_bare/agent/checkpoint/state.json" ]; then
    echo "$OUT/robustzero_hopper_seed${1}_bare/agent"; return
  fi
  [ -f "results/robots/robustzero_Hopper-v5_targetnet_seed${1}_eval.json" ] || return 1
  echo "runs/robots/robustzero_Hopper-v5_targetnet_seed${1}"
}
for seed in 0 1 2; do
  agent="$(robustzero_of $seed)" && [ -f "$agent/checkpoint/state.json" ] \
    || { echo "skip RobustZero seed $seed: no finished run"; continue; }
  rz_run="robustzero_seed${seed}_bare" rz_out="$OUT/robustzero_hopper_seed${seed}_bare"
  [ -z "${RZ_ONLY:-}" ] || [ "$RZ_ONLY" = "$rz_run" ] || continue
  [ -n "${RZ_FORCE:-}" ] || [ ! -f "$rz_out/report.json" ] || continue
  echo "$B robustness --checkpoint $agent --eps 0.075 --eps-unit std \
--out $rz_out --seen $RZ_SEEN --episodes 10 --seed 12345 --adv-steps 50000 --adv-seed 0 \
--ppo-seeds 2 --ppo-settings default,entropy --corners 16 --corner-episodes 2 > $LOGS/$rz_run.log 2>&1" >> "$rz_jobs"
done
# Beside each report's portfolio: the white-box critic attack (`--attack critic`, written after
# these reports were made; `rz_train robustness --critic` puts it in the portfolio) and longer
# attackers: a 50k-step PPO sees only ~50 Hopper episodes, so PPO is trained 4x longer (200k
# steps, seed 100) against seed 1 with the filter and without it. Each is evaluated on the
# reports' episodes.
EXTRA="$OUT/extra"
for seed in 1 0 2; do
  agent="$(agent_of $seed)" && [ -f "$agent/checkpoint/state.json" ] || continue
  for flags in "--filter bias" ""; do
    tag="seed${seed}_$([ -n "$flags" ] && echo filter || echo bare)"
    [ -z "${RZ_ONLY:-}" ] || [ "$RZ_ONLY" = "extra_$tag" ] || continue
    [ -n "${RZ_FORCE:-}" ] || [ ! -f "$EXTRA/critic_$tag.json" ] || continue
    echo "$B eval --checkpoint $agent --attack critic --eps 0.075 --eps-unit std $flags --episodes 10 \
--seed 12345 --json $EXTRA/critic_$tag.json > $LOGS/critic_$tag.log 2>&1" >> "$jobs_file"
    [ "$seed" = 1 ] || continue
    [ -n "${RZ_FORCE:-}" ] || [ ! -f "$EXTRA/long_ppo_$tag.json" ] || continue
    echo "$B adversary --victim $agent --eps 0.075 --eps-unit std --env-steps 200000 --seed 100 \
$flags --out $EXTRA/long_ppo_$tag > $LOGS/long_$tag.log 2>&1 && $B eval --checkpoint $agent \
--attack ppo:$EXTRA/long_ppo_$tag --eps 0.075 --eps-unit std $flags --episodes 10 --seed 12345 \
--json $EXTRA/long_ppo_$tag.json >> $LOGS/long_$tag.log 2>&1" >> "$jobs_file"
  done
done
mkdir -p "$EXTRA"
xargs -P "${RZ_JOBS:-2}" -I{} bash -c {} < "$jobs_file"
rm -f "$jobs_file"
xargs -P "${RZ_JOBS:-2}" -I{} bash -c {} < "$rz_jobs"
rm -f "$rz_jobs"
python3 scripts/summarize_defense_hopper.py "$OUT"
