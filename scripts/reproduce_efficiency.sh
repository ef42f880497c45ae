#!/usr/bin/env bash
# results/efficiency: sample efficiency of the learner (issue 32). CartPole-v1, seeds 0-2,
# 12,000 env steps, greedy evaluation (10 episodes) every 1,000 env steps; each variant is a
# JSON overlay in results/efficiency/configs/ on CartPole's defaults. Groups:
#   replay   default (0.25 updates per env step) | rr1 (1.0) | rr1_reanalyse (1.0 + online
#            Reanalyse of 256 steps per iteration) | rr1_min500 (1.0, batch 128, learning from
#            500 steps in replay on)
#   combined rr2_min500 (2.0, batch 128, from 500 steps) | rr1_min500_reanalyse (rr1_min500 +
#            Reanalyse 256) | gumbel16_rr1_min500 (rr1_min500 with the Gumbel root at 16 sims)
#   gumbel   puct8 | gumbel8 (8 simulations, pUCT or Gumbel root) | gumbel50 (50 simulations;
#            pUCT at 50 is `default`)
#   pendulum Pendulum-v1 (its defaults: K = 20, Reanalyse, 5 uniform root children), 30,000 env
#            steps, evaluation every 2,000: puct8 | gumbel8 | puct50 | gumbel50 | puct200 (its
#            default, 200 simulations) (configs/pendulum/)
#   pendulum50 puct50 | gumbel50 of the pendulum group, seeds 3-4 added (seeds 0-2 are the pendulum
#            group's runs): the 50-simulation comparison on 5 seeds
#   search   no training: the committed S-MuZero CartPole agents of results/robust_protocols
#            (seeds 0, 1; trained with pUCT at 50) evaluated with each root rule at 2-50
#            simulations, 20 episodes each, into results/efficiency/search_eval/
#   wallclock lt1 | lt2: the default CartPole run with its learner on 1 or 2 threads
#            (`learner_threads`), seeds 0-1, one run at a time on an otherwise idle machine
#   cross    no training: the puct8 and gumbel8 CartPole agents (runs/efficiency/, from the
#            gumbel group) each evaluated with both root rules at 8 simulations, 20 episodes,
#            into results/efficiency/cross_eval/ (which rule trained it vs which one acts)
#   bash scripts/reproduce_efficiency.sh [GROUP...]     # default: every group
# A run whose metrics are in results/efficiency/<run>/ is skipped. RZ_JOBS jobs at a time
# (default 1). scripts/summarize_efficiency.py makes summary.json and README.md.
set -euo pipefail
cd "${RZ_ROOT:-$(dirname "$0")/..}"  # RZ_ROOT: the repo, for a copy of this script run elsewhere
source scripts/lib.sh
rz_build -p rz_train
B="${RZ_BIN:-$RZ_TRAIN}"
OUT=results/efficiency
RUNS=runs/efficiency
mkdir -p "$RUNS/logs"
declare -A GROUP=(
  [replay]="default rr1 rr1_reanalyse rr1_min500"
  [combined]="rr2_min500 rr1_min500_reanalyse gumbel16_rr1_min500"
  [gumbel]="puct8 gumbel8 gumbel50"
  [pendulum]="puct8 gumbel8 puct50 gumbel50 puct200"
  [wallclock]="lt1 lt2"
  [pendulum50]="puct50 gumbel50"
)
groups=("$@")
[ ${#groups[@]} -gt 0 ] || groups=(replay combined gumbel pendulum pendulum50 wallclock search cross)
jobs_file="$(mktemp)"
for g in "${groups[@]}"; do
  if [ "$g" = cross ]; then
    mkdir -p "$OUT/cross_eval"
    for seed in 0 1 2; do
      for trained in puct8 gumbel8; do
        for root in puct gumbel; do
          tag="${trained}_cartpole_seed${seed}_${root}8"
          [ ! -f "$OUT/cross_eval/$tag.json" ] || continue
          echo "$B eval --checkpoint $RUNS/${trained}_cartpole_seed${seed} --search-root $root \
--simulations 8 --episodes 20 --seed 12345 --json $OUT/cross_eval/$tag.json > /dev/null \
2>> $RUNS/logs/cross_eval.log" >> "$jobs_file"
        done
      done
    done
    continue
  fi
  if [ "$g" = search ]; then
    mkdir -p "$OUT/search_eval"
    for seed in 0 1; do
      for root in puct gumbel; do
        for sims in 2 4 8 16 50; do
          tag="smuzero_cartpole_seed${seed}_${root}${sims}"
          [ ! -f "$OUT/search_eval/$tag.json" ] || continue
          echo "$B eval --checkpoint results/robust_protocols/smuzero_cartpole_seed${seed}/agent \
--search-root $root --simulations $sims --episodes 20 --seed 12345 \
--json $OUT/search_eval/$tag.json > /dev/null 2>> $RUNS/logs/search_eval.log" >> "$jobs_file"
        done
      done
    done
    continue
  fi
  [ -n "${GROUP[$g]:-}" ] || { echo "unknown group $g (replay | combined | gumbel | pendulum | pendulum50 | wallclock | search | cross)" >&2; exit 2; }
  env=cartpole; steps=12000; configs="$OUT/configs"
  case "$g" in pendulum*) env=pendulum; steps=30000; configs="$OUT/configs/pendulum" ;; esac
  seeds="0 1 2"; [ "$g" != wallclock ] || seeds="0 1"; [ "$g" != pendulum50 ] || seeds="0 1 2 3 4"
  for seed in $seeds; do
    for variant in ${GROUP[$g]}; do
      run="${variant}_${env}_seed${seed}"
      [ ! -f "$OUT/$run/metrics.jsonl" ] || continue
      echo "rm -rf $RUNS/$run && $B train --env $env --env-steps $steps --seed $seed \
--config $configs/$variant.json --out $RUNS/$run > $RUNS/logs/$run.log 2>&1 \
&& mkdir -p $OUT/$run && cp $RUNS/$run/config.json $OUT/$run/config.json \
&& cp $RUNS/$run/metrics.jsonl $OUT/$run/metrics.jsonl" >> "$jobs_file"
    done
  done
done
xargs -P "${RZ_JOBS:-1}" -I{} bash -c {} < "$jobs_file"
rm -f "$jobs_file"
python3 scripts/summarize_efficiency.py "$OUT"
