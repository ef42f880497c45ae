#!/usr/bin/env bash
# Regenerates the results' plots from their committed JSON (scripts/plots.py says which and how):
#   bash scripts/plots.sh [--missing] [FOLDER...]     # default: every folder of results/
# Needs rz_train (built unless SKIP_BUILD=1) and the sim-bridge venv (matplotlib; made if missing).
set -euo pipefail
source "$(dirname "$0")/lib.sh"
rz_build -p rz_train
rz_venv
exec "$RZ_VENV_PYTHON" scripts/plots.py "$@"
