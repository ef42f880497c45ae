#!/usr/bin/env bash
# results/defenses: the run-time defenses of issue 29 (the eps-ball max-min, --defense, and
# the bias-estimating filter, --filter) on the committed CartPole agents of
# results/robust_protocols, judged by `rz_train robustness` at the separating eps 0.05 (raw
# units): every adversary of the adaptive portfolio (3 PPO seeds x 2 settings, DDPG, mad, all
# 16 corners) is trained or searched against the *defended* agent. Two jobs at a time; a rerun
# skips finished reports and reuses every adversary already trained (same settings, weights,
# defense).
#   bash scripts/reproduce_defense.sh            # all of them
#   RZ_ONLY=smuzero_cartpole_seed0 bash ...      # one agent (both defenses)
#   RZ_ONLY=smuzero-sa1000_cartpole_seed0 bash ... # one SA-trained agent: trained, then judged
#   RZ_ONLY=long_smuzero_cartpole_seed0 bash ...  # only that seed's longer attackers
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib.sh
rz_build --workspace
B="${RZ_BIN:-$RZ_TRAIN}"
SRC=results/robust_protocols
OUT=results/defenses
LOGS=runs/defenses_logs
mkdir -p "$LOGS"
jobs_file="$(mktemp)"
# agent:seeds:flag spec (--defense: the eps-ball max-min; --filter: the bias filter; both: filter
# first). The filter, the defense that helps (alone and with the ball), is judged on every seed robust_protocols has for
# S-MuZero (0-4) and S-MuZero-random (0-3), so issue 29's bar compares like with like.
PLAN=(
  "smuzero:0 1 2 3 4:--filter bias" "robustzero:0 1:--filter bias" "smuzero-random:0 1 2 3:--filter bias"
  "smuzero:0 1 2 3 4:--filter bias --defense ball" "smuzero:0 1:--defense ball" "smuzero:0 1:--defense ball,agg=mean"
)
for entry in "${PLAN[@]}"; do
  agent="${entry%%:*}"; rest="${entry#*:}"; seeds="${rest%%:*}"; flags="${rest#*:}"
  for seed in $seeds; do
    run="${agent}_cartpole_seed${seed}"
    [ -z "${RZ_ONLY:-}" ] || [ "$RZ_ONLY" = "$run" ] || continue
    seen=()
    # The training attacker of this seed (S-MuZero's PPO at eps 0.2), as in robust_protocols.
    [ "$agent" = smuzero ] || seen=(--seen "$SRC/smuzero_cartpole_seed${seed}/eps0.2/adversaries/ppo-default-s${seed}")
    # Folder tag: the flags' values, "filter" for the filter (ball, ball_agg-mean, filter, filter_ball).
    tag="$(echo "$flags" | sed -e 's/--filter bias/filter/' -e 's/--defense //' -e 's/ /_/g' -e 's/,/_/g' -e 's/=/-/g')"
    out="$OUT/${run}_${tag}"
    # A finished report is kept (RZ_FORCE=1 judges it again, reusing its adversaries).
    [ -n "${RZ_FORCE:-}" ] || [ ! -f "$out/report.json" ] || continue
    echo "$B robustness --checkpoint $SRC/$run/agent --eps 0.05 --out $out $flags \
--episodes 50 --seed 12345 --adv-steps 50000 --adv-seed $seed \
--ppo-seeds 3 --ppo-settings default,entropy --corners 64 --corner-episodes 5 ${seen[*]:-} \
> $LOGS/${run}_${tag}.log 2>&1" >> "$jobs_file"
  done
done
# Agents trained with a defense: S-MuZero with the SA-style smoothness regulariser on h
# (results/defenses/configs/sa1000_eps0.05.json: kappa 1000 inside the eps-0.05 box), seeds 0-1,
# 50k env steps, trained here into runs/defenses/ (not committed: a probe's agents), then judged
# bare and with the bias filter like the agents above (no seen attacker: S-MuZero trains clean).
TRAINED=runs/defenses
train_file="$(mktemp)"
for seed in 0 1; do
  run="smuzero-sa1000_cartpole_seed${seed}"
  [ -z "${RZ_ONLY:-}" ] || [ "$RZ_ONLY" = "$run" ] || continue
  agent="$TRAINED/$run"
  todo=""
  for entry in "bare:" "filter:--filter bias"; do
    tag="${entry%%:*}"; flags="${entry#*:}"
    out="$OUT/${run}_${tag}"
    [ -n "${RZ_FORCE:-}" ] || [ ! -f "$out/report.json" ] || continue
    todo=1
    echo "$B robustness --checkpoint $agent --eps 0.05 --out $out $flags \
--episodes 50 --seed 12345 --adv-steps 50000 --adv-seed $seed \
--ppo-seeds 3 --ppo-settings default,entropy --corners 64 --corner-episodes 5 \
> $LOGS/${run}_${tag}.log 2>&1" >> "$jobs_file"
  done
  [ -n "$todo" ] || continue
  if [ -f "$agent/checkpoint/state.json" ]; then
    echo "$B train --resume $agent > $LOGS/train_$run.log 2>&1" >> "$train_file"
  else
    echo "$B train --env cartpole --algo smuzero --env-steps 50000 --seed $seed \
--config $OUT/configs/sa1000_eps0.05.json --out $agent > $LOGS/train_$run.log 2>&1" >> "$train_file"
  fi
done
mkdir -p "$TRAINED"
xargs -P "${RZ_JOBS:-2}" -I{} bash -c {} < "$train_file"
rm -f "$train_file"
# Longer attackers: several 50k-step PPO members were still improving against the filtered
# agent, so PPO is trained 4x longer (200k steps, seed 100) against S-MuZero bare and with the
# filter (seeds 0-1), and with filter + ball (every seed: the row that meets issue 29's bar),
# each evaluated on the report's episodes. seeds:flags entries; the tag as the reports' folders.
LONG="$OUT/long_ppo"
for entry in "0 1:--filter bias" "0 1:" "0 1 2 3 4:--filter bias --defense ball"; do
  seeds="${entry%%:*}"; flags="${entry#*:}"
  kind="$(echo "${flags:-bare}" | sed -e 's/--filter bias/filter/' -e 's/ --defense ball/_ball/')"
  for seed in $seeds; do
    run="smuzero_cartpole_seed${seed}"
    [ -z "${RZ_ONLY:-}" ] || [ "$RZ_ONLY" = "$run" ] || [ "$RZ_ONLY" = "long_$run" ] || continue
    tag="${run}_${kind}"
    [ -n "${RZ_FORCE:-}" ] || [ ! -f "$LONG/$tag.json" ] || continue
    echo "$B adversary --victim $SRC/$run/agent --eps 0.05 --env-steps 200000 --seed 100 $flags \
--out $LONG/$tag > $LOGS/long_$tag.log 2>&1 && $B eval --checkpoint $SRC/$run/agent --attack ppo:$LONG/$tag \
--eps 0.05 $flags --episodes 50 --seed 12345 --json $LONG/$tag.json >> $LOGS/long_$tag.log 2>&1" >> "$jobs_file"
  done
done
# A temporal attack family the portfolio lacks: a corner whose sign flips every P steps
# (`switch:SIGNS@P`), against S-MuZero bare and filtered, on the report's episodes.
SWITCH="$OUT/switch"
mkdir -p "$SWITCH"
for seed in 0 1; do
  run="smuzero_cartpole_seed${seed}"
  [ -z "${RZ_ONLY:-}" ] || [ "$RZ_ONLY" = "$run" ] || continue
  for signs in +--- -+++ ++-+ --+-; do
    for period in 5 20 50 100; do
      for flags in "--filter bias" ""; do
        tag="${run}_switch${signs}@${period}_$([ -n "$flags" ] && echo filter || echo bare)"
        [ -n "${RZ_FORCE:-}" ] || [ ! -f "$SWITCH/$tag.json" ] || continue
        echo "$B eval --checkpoint $SRC/$run/agent --attack switch:$signs@$period --eps 0.05 $flags \
--episodes 50 --seed 12345 --json $SWITCH/$tag.json > /dev/null 2>> $LOGS/switch.log" >> "$jobs_file"
      done
    done
  done
done
xargs -P "${RZ_JOBS:-2}" -I{} bash -c {} < "$jobs_file"
rm -f "$jobs_file"
python3 scripts/summarize_defense.py "$OUT"
