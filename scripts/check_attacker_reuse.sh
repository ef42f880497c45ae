#!/usr/bin/env bash
# Checks the attacker reuse of scripts/reproduce_robust_results.sh (issue 4): S-MuZero's PPO judge
# (JUDGE_OUT/smuzero_<env>_seed<k>/adversary_ppo) taken as the step-2 training attacker must
# reproduce a committed run (OUT/NAME_<env>_seed<k>) that trained against the step-2 attacker. It
# retrains that run for its first LINES metrics lines and compares them with the committed
# train_metrics.jsonl, wall_s aside. Exit 0 when identical. About 1.5 min for the default (the
# first line after the first refresh). TRAIN_CONFIG= (empty) trains with no overlay, as the
# main agents do; a budget check's seed whose attacker reproduce_budget_check.sh made:
#   ENV=pendulum SEED=3 OUT=results/robust_pendulum_100k JUDGE_OUT=results/robust_more_seeds \
#     NAME=robustzero ALGO=robustzero TRAIN_CONFIG= bash scripts/check_attacker_reuse.sh
# Overrides: ENV=cartpole SEED=0 EPS=0.2 OUT=results/robust JUDGE_OUT=OUT NAME=smuzero-worst-refresh
#            ALGO=smuzero-worst TRAIN_CONFIG=scripts/configs/robust_refresh.json LINES=2 SKIP_BUILD=1
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${RZ_CACHE:-$HOME/.cache/robustzero}/target}"
[ -n "${SKIP_BUILD:-}" ] || cargo build -p rz_train
BIN="$CARGO_TARGET_DIR/debug/rz_train"
ENV="${ENV:-cartpole}" SEED="${SEED:-0}" EPS="${EPS:-0.2}" OUT="${OUT:-results/robust}"
NAME="${NAME:-smuzero-worst-refresh}" ALGO="${ALGO:-smuzero-worst}" LINES="${LINES:-2}"
TRAIN_CONFIG="${TRAIN_CONFIG-scripts/configs/robust_refresh.json}" JUDGE_OUT="${JUDGE_OUT:-$OUT}"
committed="$OUT/${NAME}_${ENV}_seed${SEED}/train_metrics.jsonl"
judge="$JUDGE_OUT/smuzero_${ENV}_seed${SEED}/adversary_ppo"
[ -f "$committed" ] && [ -f "$judge/adversary.json" ] || { echo "need $committed and $judge" >&2; exit 2; }
steps="$(python3 -c "import json,sys; print(json.loads(open(sys.argv[1]).readlines()[-1])['env_steps'])" "$committed")"
work="$(mktemp -d)"
trap 'kill "${pid:-}" 2>/dev/null || true; rm -rf "$work"' EXIT
"$BIN" train --env "$ENV" --algo "$ALGO" --env-steps "$steps" --seed "$SEED" --eps "$EPS" \
  --adversary "ppo:$judge" ${TRAIN_CONFIG:+--config "$TRAIN_CONFIG"} --out "$work/run" > "$work/log" 2>&1 &
pid=$!
logged() { if [ -f "$work/run/metrics.jsonl" ]; then wc -l < "$work/run/metrics.jsonl"; else echo 0; fi; }
until [ "$(logged)" -ge "$LINES" ]; do
  kill -0 "$pid" 2>/dev/null || { cat "$work/log" >&2; exit 2; }
  sleep 2
done
python3 - "$committed" "$work/run/metrics.jsonl" "$LINES" <<'PY'
import json, sys
a, b, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
def lines(path):
    out = []
    for line in open(path).readlines()[:n]:
        d = json.loads(line)
        d.pop("wall_s")
        out.append(d)
    return out
old, new = lines(a), lines(b)
for i, (x, y) in enumerate(zip(old, new)):
    print(f"line {i + 1} (env_steps {x['env_steps']}): {'identical' if x == y else 'DIFFERENT'}")
sys.exit(0 if old == new else 1)
PY
