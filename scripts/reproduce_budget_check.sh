#!/usr/bin/env bash
# Reproduces a budget check of issue 4 (results/robust_pendulum_100k/, results/robust_cartpole_100k/):
# per seed, the four main agents of results/robust/'s recipe at BUDGET env steps each, RobustZero
# (BUDGET/2 per stream), S-MuZero, S-MuZero-worst and S-MuZero-random; the robust agents train
# against results/robust/'s training attacker of the same seed (ATTACKER_OUT), every agent is judged
# by fresh PPO and DDPG adversaries. Each (seed, agent) is one scripts/reproduce_robust_results.sh
# process, JOBS at a time (the machine has 2 cores; 4 at once kept them busy), logs in RUNS/logs;
# then scripts/pendulum_failures.py (Pendulum) or scripts/cartpole_reference_returns.py (CartPole)
# and scripts/summarize_robust.py on OUT. Finished runs and reports are kept, as in that script.
#
#   ENV=pendulum bash scripts/reproduce_budget_check.sh             # results/robust_pendulum_100k
#   ENV=cartpole SEEDS=2 bash scripts/reproduce_budget_check.sh     # one seed of the CartPole one
# Overrides: SEEDS="0 1 2" BUDGET=100000 JOBS=4 RUNS=runs/robust_100k ATTACKER_OUT=results/robust
#            OUT=results/robust_<ENV>_<BUDGET/1000>k SKIP_BUILD=1 NO_SUMMARY=1 (agents only);
#            EPISODES, JUDGE_ADV_STEPS and the eps variables pass through to
#            reproduce_robust_results.sh. Exits 1 naming each agent whose process failed, and 2
#            before starting anything when a seed has no training attacker to reuse.
set -euo pipefail
cd "$(dirname "$0")/.."
ENV="${ENV:-}"
case "$ENV" in
  cartpole | pendulum) ;;
  *) echo "set ENV=cartpole or ENV=pendulum (got '$ENV')" >&2; exit 2 ;;
esac
SEEDS="${SEEDS:-0 1 2}" BUDGET="${BUDGET:-100000}" JOBS="${JOBS:-4}"
RUNS="${RUNS:-runs/robust_100k}" ATTACKER_OUT="${ATTACKER_OUT:-results/robust}"
OUT="${OUT:-results/robust_${ENV}_$((BUDGET / 1000))k}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${RZ_CACHE:-$HOME/.cache/robustzero}/target}"
[ -n "${SKIP_BUILD:-}" ] || cargo build -p rz_train -p rz_bags
mkdir -p "$RUNS/logs" "$OUT"

# agent SEED VARIANT: one reproduce_robust_results.sh process for that agent. S-MuZero is the only
# agent whose STEPS is the budget (and runs/none keeps it from reusing a 50k runs/core run); the
# others keep STEPS at the default, so that the attacker they reuse is the one trained against the
# 50k-step S-MuZero of results/robust/.
agent() {
  local budget=(AGENT_STEPS="$BUDGET" ATTACKER_OUT="$ATTACKER_OUT")
  [ "$2" = smuzero ] && budget=(STEPS="$BUDGET" CORE_RUNS=runs/none)
  env SKIP_BUILD=1 NO_SUMMARY=1 ENVS="$ENV" SEEDS="$1" RUNS="$RUNS" OUT="$OUT" VARIANTS="$2" \
    "${budget[@]}" bash scripts/reproduce_robust_results.sh > "$RUNS/logs/${2}_${ENV}_seed$1.log" 2>&1
}

# RobustZero and S-MuZero-worst of a seed start side by side and share its training attacker: it
# must exist before (reusing one is safe in parallel, training it twice at once is not).
for seed in $SEEDS; do
  [ -f "$ATTACKER_OUT/smuzero_${ENV}_seed$seed/adversary_ppo/adversary.json" ] && continue
  ls "$RUNS/attacker_${ENV}_seed${seed}_eps"*/adversary.json > /dev/null 2>&1 && continue
  echo "seed $seed has no training attacker ($ATTACKER_OUT/smuzero_${ENV}_seed$seed/adversary_ppo);" \
    "make it with ENVS=$ENV SEEDS=$seed VARIANTS=smuzero OUT=$ATTACKER_OUT" \
    "bash scripts/reproduce_robust_results.sh (the 50k S-MuZero, whose PPO judge it is)" >&2
  exit 2
done

failed="$(mktemp -d)"  # one empty file per agent whose process failed
trap 'rm -rf "$failed"' EXIT
for seed in $SEEDS; do
  for variant in robustzero smuzero-worst smuzero-random smuzero; do
    while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n || true; done
    echo "$(date -u +%T) start $variant $ENV seed $seed (log $RUNS/logs/${variant}_${ENV}_seed$seed.log)"
    { agent "$seed" "$variant" || touch "$failed/${variant}_${ENV}_seed$seed"; } &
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
case "$ENV" in
  pendulum) python3 scripts/pendulum_failures.py "$OUT" ;;
  cartpole) "$PY" scripts/cartpole_reference_returns.py "$OUT" > /dev/null ;;
esac
"$PY" scripts/summarize_robust.py "$OUT"
