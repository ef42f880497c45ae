#!/usr/bin/env bash
# Reproduces a budget check of issue 4 (results/robust_pendulum_100k/, results/robust_cartpole_100k/):
# per seed, the four main agents of results/robust/'s recipe at BUDGET env steps each, RobustZero
# (BUDGET/2 per stream), S-MuZero, S-MuZero-worst and S-MuZero-random; the robust agents train
# against results/robust/'s training attacker of the same seed, every agent is judged by fresh PPO
# and DDPG adversaries. Each (seed, agent) is one scripts/reproduce_robust_results.sh process, JOBS
# at a time (the machine has 2 cores; 4 at once kept them busy), logs in RUNS/logs; then
# scripts/pendulum_failures.py (Pendulum) or scripts/cartpole_reference_returns.py (CartPole) and
# scripts/summarize_robust.py on OUT. Finished runs and reports are kept, as in that script.
#
# The training attacker of seed k is S-MuZero's PPO judge in ATTACKER_OUT (results/robust/, seeds
# 0-2) or else in MORE_SEEDS_OUT, taken only when it is the very attacker the agents' settings call
# for (eps, steps, victim: reproduce_robust_results.sh's CHECK_ATTACKER). A seed with neither
# (results/robust_more_seeds/ABOUT.md names them) gets it made first, in MORE_SEEDS_OUT, by
# results/robust/'s own recipe (`VARIANTS=smuzero` of reproduce_robust_results.sh: the 50k S-MuZero
# in ATTACKER_RUNS, then its judges), one process per seed, while the agents that need no attacker
# (S-MuZero, S-MuZero-random) start beside it; its RobustZero and S-MuZero-worst start once it is
# there (they share it, and training it twice at once into one folder would race).
#
#   ENV=pendulum SEEDS="0 1 2 3" bash scripts/reproduce_budget_check.sh  # the Pendulum folder
#   ENV=cartpole SEEDS=2 bash scripts/reproduce_budget_check.sh     # one seed of the CartPole one
# Overrides: SEEDS="0 1 2" BUDGET=100000 JOBS=4 RUNS=runs/robust_100k ATTACKER_OUT=results/robust
#            MORE_SEEDS_OUT=results/robust_more_seeds ATTACKER_RUNS=runs/robust
#            OUT=results/robust_<ENV>_<BUDGET/1000>k SKIP_BUILD=1 NO_SUMMARY=1 (agents only);
#            EPISODES, JUDGE_ADV_STEPS and the eps variables pass through to
#            reproduce_robust_results.sh. Exits 1 naming each agent (or attacker) whose process
#            failed; an attacked agent whose seed's attacker could not be made fails unstarted.
set -euo pipefail
cd "$(dirname "$0")/.."
ENV="${ENV:-}"
case "$ENV" in
  cartpole | pendulum) ;;
  *) echo "set ENV=cartpole or ENV=pendulum (got '$ENV')" >&2; exit 2 ;;
esac
SEEDS="${SEEDS:-0 1 2}" BUDGET="${BUDGET:-100000}" JOBS="${JOBS:-4}"
RUNS="${RUNS:-runs/robust_100k}" ATTACKER_OUT="${ATTACKER_OUT:-results/robust}"
MORE_SEEDS_OUT="${MORE_SEEDS_OUT:-results/robust_more_seeds}" ATTACKER_RUNS="${ATTACKER_RUNS:-runs/robust}"
OUT="${OUT:-results/robust_${ENV}_$((BUDGET / 1000))k}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${RZ_CACHE:-$HOME/.cache/robustzero}/target}"
[ -n "${SKIP_BUILD:-}" ] || cargo build -p rz_train -p rz_bags
mkdir -p "$RUNS/logs" "$OUT"

# judged DIR SEED: the seed's attacked agents would find their training attacker, in RUNS or as a
# reusable S-MuZero PPO judge in DIR (reproduce_robust_results.sh's own check, with the same
# settings the agents get).
judged() {
  env ENVS="$ENV" SEEDS="$2" RUNS="$RUNS" OUT="$OUT" ATTACKER_OUT="$1" CHECK_ATTACKER=1 \
    bash scripts/reproduce_robust_results.sh > /dev/null 2>&1
}
# attacker_out SEED: the folder the seed's attacked agents reuse the attacker from.
attacker_out() { if ! judged "$ATTACKER_OUT" "$1" && judged "$MORE_SEEDS_OUT" "$1"; then echo "$MORE_SEEDS_OUT"; else echo "$ATTACKER_OUT"; fi; }

# agent SEED VARIANT: one reproduce_robust_results.sh process for that agent. S-MuZero is the only
# agent whose STEPS is the budget (and runs/none keeps it from reusing a 50k runs/core run); the
# others keep STEPS at the default, so that the attacker they reuse is the one trained against the
# 50k-step S-MuZero of results/robust/'s recipe.
agent() {
  local budget=(AGENT_STEPS="$BUDGET" ATTACKER_OUT="$(attacker_out "$1")")
  [ "$2" = smuzero ] && budget=(STEPS="$BUDGET" CORE_RUNS=runs/none)
  env SKIP_BUILD=1 NO_SUMMARY=1 ENVS="$ENV" SEEDS="$1" RUNS="$RUNS" OUT="$OUT" VARIANTS="$2" \
    "${budget[@]}" bash scripts/reproduce_robust_results.sh > "$RUNS/logs/${2}_${ENV}_seed$1.log" 2>&1
}
# make_attacker SEED: results/robust/'s S-MuZero for the seed, judged into MORE_SEEDS_OUT.
make_attacker() {
  env SKIP_BUILD=1 NO_SUMMARY=1 ENVS="$ENV" SEEDS="$1" RUNS="$ATTACKER_RUNS" OUT="$MORE_SEEDS_OUT" \
    VARIANTS=smuzero bash scripts/reproduce_robust_results.sh > "$RUNS/logs/attacker_${ENV}_seed$1.log" 2>&1
}

failed="$(mktemp -d)"  # one empty file per agent whose process failed
trap 'rm -rf "$failed"' EXIT
# start NAME COMMAND...: runs COMMAND in the background once fewer than JOBS run; NAME is what a
# failure is reported as.
start() {
  local name="$1"; shift
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n || true; done
  echo "$(date -u +%T) start $name (log $RUNS/logs/$name.log)"
  { "$@" || touch "$failed/$name"; } &
  started=$!
}

ready="" missing="" makers=()
for seed in $SEEDS; do
  if judged "$ATTACKER_OUT" "$seed" || judged "$MORE_SEEDS_OUT" "$seed"; then
    ready="$ready $seed"
  else
    missing="$missing $seed"
  fi
done
# Longest first: the attacked agents of ready seeds, then the missing attackers, then the rest.
for seed in $ready; do
  for variant in robustzero smuzero-worst; do start "${variant}_${ENV}_seed$seed" agent "$seed" "$variant"; done
done
if [ -n "$missing" ]; then mkdir -p "$MORE_SEEDS_OUT"; fi
for seed in $missing; do
  start "attacker_${ENV}_seed$seed" make_attacker "$seed"
  makers+=("$started")
done
for seed in $SEEDS; do
  for variant in smuzero-random smuzero; do start "${variant}_${ENV}_seed$seed" agent "$seed" "$variant"; done
done
for pid in "${makers[@]}"; do wait "$pid" 2> /dev/null || true; done  # (127 if wait -n took it)
for seed in $missing; do
  for variant in robustzero smuzero-worst; do
    if judged "$MORE_SEEDS_OUT" "$seed"; then
      start "${variant}_${ENV}_seed$seed" agent "$seed" "$variant"
    else
      echo "$variant $ENV seed $seed: no reusable training attacker in $MORE_SEEDS_OUT (see" \
        "$RUNS/logs/attacker_${ENV}_seed$seed.log); not started" >&2
      touch "$failed/${variant}_${ENV}_seed$seed"
    fi
  done
done
wait
if [ -n "$(ls "$failed")" ]; then
  echo "failed: $(ls "$failed" | tr '\n' ' ')(logs in $RUNS/logs)" >&2
  exit 1
fi

[ -z "${NO_SUMMARY:-}" ] || exit 0
PY="${RZ_CACHE:-$HOME/.cache/robustzero}/venv/bin/python"
[ -x "$PY" ] || bash sim_bridge/setup_venv.sh
# post DIR: the folder's failure table (Pendulum) or reference returns (CartPole), then its pages.
post() {
  case "$ENV" in
    pendulum) python3 scripts/pendulum_failures.py "$1" ;;
    cartpole) "$PY" scripts/cartpole_reference_returns.py "$1" > /dev/null ;;
  esac
  "$PY" scripts/summarize_robust.py "$1"
}
post "$OUT"
# The 50k S-MuZero agents made for their attackers are results in their own right (more seeds of
# results/robust/'s S-MuZero): their folder gets the same post-processing.
if ls "$MORE_SEEDS_OUT/smuzero_${ENV}_seed"*/report.json > /dev/null 2>&1; then post "$MORE_SEEDS_OUT"; fi
