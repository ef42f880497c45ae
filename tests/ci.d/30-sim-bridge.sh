#!/usr/bin/env bash
# CI suite: the sim bridge. Creates/updates the venv (sim_bridge/setup_venv.sh, fast when
# nothing changed), then runs the pytest suite of sim_bridge/tests with the venv's Python
# (including the IEEE volt-var environment tests: test_voltvar_*.py, test_hybrid_actions.py).
# Bounded in time; exits non-zero on any failure, including "no tests collected" (pytest 5).
set -euo pipefail
cd "$(dirname "$0")/../.."
SETUP_LIMIT_S="${RZ_SETUP_LIMIT_S:-900}"
TEST_LIMIT_S="${RZ_SIM_BRIDGE_TEST_LIMIT_S:-600}"

echo "-- sim_bridge/setup_venv.sh (limit ${SETUP_LIMIT_S} s)"
timeout --kill-after=10 "$SETUP_LIMIT_S" bash sim_bridge/setup_venv.sh || {
  rc=$?; echo "30-sim-bridge: setup_venv.sh failed (exit $rc; 124 = timed out)" >&2; exit 1; }

# shellcheck source=../../sim_bridge/env.sh
source sim_bridge/env.sh
echo "-- pytest sim_bridge/tests with $RZ_PYTHON (limit ${TEST_LIMIT_S} s)"
set +e
(cd sim_bridge && timeout --kill-after=10 "$TEST_LIMIT_S" "$RZ_PYTHON" -m pytest -q -p no:cacheprovider tests)
rc=$?
set -e
case $rc in
  0) echo "30-sim-bridge: passed" ;;
  5) echo "30-sim-bridge: FAILED: pytest collected no tests" >&2; exit 1 ;;
  124|137) echo "30-sim-bridge: FAILED: tests exceeded ${TEST_LIMIT_S} s" >&2; exit 1 ;;
  *) echo "30-sim-bridge: FAILED (pytest exit $rc)" >&2; exit 1 ;;
esac
