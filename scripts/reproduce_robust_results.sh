#!/usr/bin/env bash
# Reproduces results/robust/ (issue 4): RobustZero, its baselines and its ablations, each judged by
# `rz_train robustness` (natural, worst case = a PPO adversary trained against THAT agent, uniform
# random case, unseen gaussian and DDPG, eps sweep).
#
# The two-stage recipe, per task and seed (every agent gets the same env-step budget STEPS):
#   1. S-MuZero:       rz_train train --algo smuzero      (reused from runs/core when it finished STEPS)
#   2. the attacker:   rz_train adversary --victim <S-MuZero run> --algo ppo --eps EPS   (TRAIN_ADV_STEPS)
#                      (only when VARIANTS holds an agent trained under it: robustzero*, smuzero-worst)
#                      (or, when OUT already holds S-MuZero's report, its PPO judge: the same call;
#                      S-MuZero itself is then retrained only when the smuzero variant is asked for;
#                      scripts/check_attacker_reuse.sh checks the two agree)
#   3. robust agents:  rz_train train --algo robustzero|smuzero-worst|smuzero-random
#                        [--ablation cl|w1|w2|only-wc|only-rc] --adversary ppo:<step-2 dir> --eps EPS
#   4. judge:          rz_train robustness --checkpoint <run> --eps EPS  (fresh PPO + DDPG adversaries)
# then scripts/summarize_robust.py writes results/robust/README.md (+ summary.json, PNG per task).
#
# Finished runs and reports are kept (FORCE=1 redoes reports), so the script can be stopped and
# rerun, and split across processes by ENVS/SEEDS/VARIANTS. Variants run in the order given. An
# agent whose report is kept trains nothing, not even on a fresh clone where runs/ is empty.
# Overrides: ENVS="cartpole pendulum" SEEDS="0 1 2" STEPS=50000 EPISODES=50 VARIANTS="..."
#            TRAIN_ADV_STEPS / JUDGE_ADV_STEPS (PPO/DDPG steps; default 50000 CartPole, 80000 Pendulum)
#            RUNS=runs/robust CORE_RUNS=runs/core OUT=results/robust SKIP_BUILD=1 NO_SUMMARY=1
#            TRAIN_CONFIG=FILE  a config overlay for the step-3 agents (not S-MuZero), with
#            NAME_SUFFIX=-xyz   appended to their names, e.g. the ATLA-style attacker refresh:
#            TRAIN_CONFIG=scripts/configs/robust_refresh.json NAME_SUFFIX=-refresh
#            AGENT_STEPS=N  env steps of the step-3 agents only (default STEPS; S-MuZero and the
#                           attacker keep STEPS), for budget checks such as a 100k-step RobustZero
#            ATTACKER_OUT=DIR  where S-MuZero's judged reports are looked up for attacker reuse
#                           (default OUT), e.g. ATTACKER_OUT=results/robust with a new OUT
#            CHECK_ATTACKER=1  do nothing; exit 0 when every ENVS x SEEDS has the training
#                           attacker that steps 2-3 would use (in RUNS, or a reusable judge in
#                           ATTACKER_OUT), 1 when one would have to be trained
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${RZ_CACHE:-$HOME/.cache/robustzero}/target}"
[ -n "${SKIP_BUILD:-}${CHECK_ATTACKER:-}" ] || cargo build -p rz_train
BIN="$CARGO_TARGET_DIR/debug/rz_train"
ENVS="${ENVS:-cartpole pendulum}"
SEEDS="${SEEDS:-0 1 2}"
STEPS="${STEPS:-50000}"
EPISODES="${EPISODES:-50}"
RUNS="${RUNS:-runs/robust}"
CORE_RUNS="${CORE_RUNS:-runs/core}"
OUT="${OUT:-results/robust}"
ATTACKER_OUT="${ATTACKER_OUT:-$OUT}"
AGENT_STEPS="${AGENT_STEPS:-$STEPS}"
VARIANTS="${VARIANTS:-smuzero robustzero smuzero-worst smuzero-random robustzero/cl robustzero/w1 robustzero/w2 robustzero/only-wc robustzero/only-rc}"
[ -n "${CHECK_ATTACKER:-}" ] || mkdir -p "$RUNS" "$OUT"

# finished RUN [N]: RUN's checkpoint has trained N env steps (default STEPS).
# (anchored: a 500000-step run is not a finished 50000-step one)
finished() { [ -f "$1/checkpoint/state.json" ] && grep -qE "\"env_steps\": ${2:-$STEPS}([^0-9]|$)" "$1/checkpoint/state.json"; }
eps_of() { case "$1" in cartpole) echo "${CARTPOLE_EPS:-0.2}" ;; *) echo "${PENDULUM_EPS:-0.2}" ;; esac; }
adv_steps_of() { case "$1" in cartpole) echo 50000 ;; *) echo 80000 ;; esac; }
# same_attacker FILE ENV SEED EPS STEPS: FILE is a PPO adversary trained for STEPS env steps (PPO
# rounds up to whole rollouts of its saved num_envs x rollout_steps) at EPS with SEED against the
# S-MuZero run smuzero_ENV_seedSEED of this script's STEPS.
same_attacker() {
  [ -f "$1" ] && python3 - "$@" "$STEPS" <<'PY'
import json, pathlib, sys
f, env, seed, eps, steps, victim_steps = sys.argv[1:]
m = json.load(open(f))
rollout = m["config"]["ppo"]["num_envs"] * m["config"]["ppo"]["rollout_steps"]
ok = (m["algo"] == "ppo" and m["env"] == env and m["seed"] == int(seed)
      and abs(m["eps"] - float(eps)) < 1e-9
      and int(steps) <= m["env_steps"] < int(steps) + rollout
      and pathlib.PurePath(m["victim"]).name == f"smuzero_{env}_seed{seed}"
      and m["victim_env_steps"] == int(victim_steps))
sys.exit(0 if ok else 1)
PY
}

# name_of VARIANT: its run and report name (robustzero/cl -> robustzero-cl, plus NAME_SUFFIX).
name_of() {
  local algo="${1%%/*}" ablation=""
  [ "$1" != "$algo" ] && ablation="${1#*/}"
  if [ "$algo" = smuzero ]; then echo smuzero; else echo "${algo}${ablation:+-$ablation}${NAME_SUFFIX:-}"; fi
}
# kept VARIANT ENV SEED: its report is there and stays (no FORCE), so nothing of it is (re)trained.
kept() { [ -z "${FORCE:-}" ] && [ -f "$OUT/$(name_of "$1")_$2_seed$3/report.json" ]; }

for env in $ENVS; do
  eps="$(eps_of "$env")"
  train_adv_steps="${TRAIN_ADV_STEPS:-$(adv_steps_of "$env")}"
  judge_adv_steps="${JUDGE_ADV_STEPS:-$(adv_steps_of "$env")}"
  for seed in $SEEDS; do
    adv="$RUNS/attacker_${env}_seed${seed}_eps${eps}"
    judged="$ATTACKER_OUT/smuzero_${env}_seed${seed}/adversary_ppo"
    if [ -n "${CHECK_ATTACKER:-}" ]; then
      [ -f "$adv/adversary.json" ] ||
        same_attacker "$judged/adversary.json" "$env" "$seed" "$eps" "$train_adv_steps" || exit 1
      continue
    fi
    # The variants still to report; of them only those trained under the attacker need it
    # (S-MuZero and S-MuZero-random alone train none).
    todo="" needs_adv=""
    for variant in $VARIANTS; do kept "$variant" "$env" "$seed" || todo="$todo $variant"; done
    for variant in $todo; do
      case "${variant%%/*}" in robustzero | smuzero-worst) needs_adv=1 ;; esac
    done
    missing_adv=""
    [ -n "$needs_adv" ] && [ ! -f "$adv/adversary.json" ] && missing_adv=1
    if [ -n "$missing_adv" ] &&
      same_attacker "$judged/adversary.json" "$env" "$seed" "$eps" "$train_adv_steps"; then
      # Step 4 of S-MuZero's report trained its PPO judge with the very call step 2 makes (same
      # victim, eps, steps, seed and default settings), so that judge IS the training attacker.
      echo "== [2] reuse $judged as the training attacker (the same adversary::train call)"
      # Copied aside and renamed into place, so that a process of the same seed started beside this
      # one (scripts/reproduce_budget_check.sh runs one per agent) sees either no attacker or a
      # whole one, never a half-written actor.bpk.
      tmp="$(mktemp -d "$adv.XXXXXX")"
      cp "$judged/actor.bpk" "$judged/adversary.json" "$tmp/"
      if ! mv -T "$tmp" "$adv" 2> /dev/null; then
        # $adv is there: another process's whole copy, or a stale folder without adversary.json.
        if [ -f "$adv/adversary.json" ]; then rm -rf "$tmp"; else rm -rf "$adv" && mv -T "$tmp" "$adv"; fi
      fi
      missing_adv=""
    fi
    base="$CORE_RUNS/smuzero_${env}_seed${seed}"
    needs_base="$missing_adv"
    case " $todo " in *" smuzero "*) needs_base=1 ;; esac
    if [ -n "$needs_base" ] && ! finished "$base"; then
      base="$RUNS/smuzero_${env}_seed${seed}"
      if ! finished "$base"; then
        rm -rf "$base"
        echo "== [1] train smuzero $env seed $seed"
        "$BIN" train --env "$env" --algo smuzero --env-steps "$STEPS" --seed "$seed" --out "$base"
      fi
    fi
    if [ -n "$missing_adv" ]; then
      rm -rf "$adv"
      echo "== [2] train the PPO training attacker against $base ($train_adv_steps steps)"
      "$BIN" adversary --victim "$base" --algo ppo --eps "$eps" --env-steps "$train_adv_steps" \
        --seed "$seed" --out "$adv" > /dev/null
    fi
    for variant in $VARIANTS; do
      algo="${variant%%/*}"
      ablation=""
      [ "$variant" != "$algo" ] && ablation="${variant#*/}"
      name="$(name_of "$variant")"
      rep="$OUT/${name}_${env}_seed${seed}"
      if kept "$variant" "$env" "$seed"; then
        echo "== keep $rep"
        continue
      fi
      if [ "$algo" = smuzero ]; then
        run="$base"
      else
        run="$RUNS/${name}_${env}_seed${seed}"
        if ! finished "$run" "$AGENT_STEPS"; then
          rm -rf "$run"
          echo "== [3] train $name $env seed $seed"
          args=(--env "$env" --algo "$algo" --env-steps "$AGENT_STEPS" --seed "$seed" --eps "$eps" --out "$run")
          [ -n "$ablation" ] && args+=(--ablation "$ablation")
          [ "$algo" != smuzero-random ] && args+=(--adversary "ppo:$adv")
          [ -n "${TRAIN_CONFIG:-}" ] && args+=(--config "$TRAIN_CONFIG")
          /usr/bin/time -f "%e s wall" "$BIN" train "${args[@]}" > "$RUNS/${name}_${env}_seed${seed}.log" 2>&1
        fi
      fi
      echo "== [4] robustness $name $env seed $seed eps $eps"
      /usr/bin/time -f "%e s wall" "$BIN" robustness --checkpoint "$run" --eps "$eps" --out "$rep" \
        --episodes "$EPISODES" --adv-steps "$judge_adv_steps" --seed 12345 --adv-seed "$seed" > /dev/null
      cp "$run/metrics.jsonl" "$rep/train_metrics.jsonl"
      cp "$run/config.json" "$rep/train_config.json"
      # A refreshing run's attacker as it ended (PPO steps, refresh wall time, last victim return).
      if [ -f "$run/checkpoint/adversary/adversary.json" ]; then
        cp "$run/checkpoint/adversary/adversary.json" "$rep/refreshed_adversary.json"
      fi
      for png in learning_curve robust_weights; do
        if [ -f "$run/$png.png" ]; then cp "$run/$png.png" "$rep/$png.png"; fi
      done
    done
  done
done
[ -z "${CHECK_ATTACKER:-}" ] || exit 0
if [ -z "${NO_SUMMARY:-}" ]; then
  PY="${RZ_CACHE:-$HOME/.cache/robustzero}/venv/bin/python"
  [ -x "$PY" ] || bash sim_bridge/setup_venv.sh
  case " $ENVS " in *" cartpole "*) "$PY" scripts/cartpole_reference_returns.py "$OUT" > /dev/null ;; esac
  "$PY" scripts/summarize_robust.py "$OUT"
fi
