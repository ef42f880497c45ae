# The shared preamble of the scripts in scripts/ (source it; it changes directory to the repo root).
#   RZ_CACHE          the cache (default ~/.cache/robustzero): venv, build outputs
#   CARGO_TARGET_DIR  the cargo target folder (default $RZ_CACHE/target)
#   RZ_TRAIN          $CARGO_TARGET_DIR/debug/rz_train (RZ_BIN_DIR: the folder of the binaries)
#   RZ_VENV_PYTHON    the sim-bridge venv's Python (${RZ_VENV:-$RZ_CACHE/venv}/bin/python)
#   rz_build ARGS...  `cargo build ARGS...` unless SKIP_BUILD is set
#   rz_venv           makes the venv when it is missing (sim_bridge/setup_venv.sh)
# scripts/rzenv.py is the same for the Python scripts.
RZ_REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$RZ_REPO"
export RZ_CACHE="${RZ_CACHE:-$HOME/.cache/robustzero}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$RZ_CACHE/target}"
RZ_BIN_DIR="$CARGO_TARGET_DIR/debug"
RZ_TRAIN="$RZ_BIN_DIR/rz_train"
RZ_VENV_PYTHON="${RZ_VENV:-$RZ_CACHE/venv}/bin/python"

rz_build() { [ -n "${SKIP_BUILD:-}" ] || cargo build "$@"; }
rz_venv() { [ -x "$RZ_VENV_PYTHON" ] || bash "$RZ_REPO/sim_bridge/setup_venv.sh"; }
