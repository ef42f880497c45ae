#!/usr/bin/env bash
# CI suite: the gymnasium vector-env worker (rz_gym) end to end. Needs the venv (gymnasium,
# MuJoCo), so its tests are #[ignore]d in the plain `cargo test --workspace` and run here after
# sim_bridge/setup_venv.sh: episode ends under SAME_STEP autoreset (terminated vs truncated,
# final observations) on a scripted env, hybrid Dict actions through the env, real env spaces,
# seeded reproducibility, refusal of unsupported spaces, a dying and a hanging worker, and no
# Python process outliving a close, a drop or a SIGKILLed learner.
set -euo pipefail
cd "$(dirname "$0")/../.."
export RZ_CACHE="${RZ_CACHE:-$HOME/.cache/robustzero}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$RZ_CACHE/target}"
timeout --kill-after=10 "${RZ_SETUP_LIMIT_S:-900}" bash sim_bridge/setup_venv.sh >/dev/null \
  || { echo "32-gym-worker: setup_venv.sh failed" >&2; exit 1; }
# shellcheck source=../../sim_bridge/env.sh
source sim_bridge/env.sh
export RZ_PYTHON
timeout --kill-after=10 900 cargo test -q -p rz_gym --test worker --test learner -- --ignored --test-threads=2 \
  || { echo "32-gym-worker: FAILED" >&2; exit 1; }
echo "32-gym-worker: passed"
