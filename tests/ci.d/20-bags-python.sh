#!/usr/bin/env bash
# External readers judge our bags: a bag written by rz_bags (Rust) must decode, message for
# message, to the values written, in PyPI `mcap` + `mcap-ros2-support` and in `rosbags`
# (which must also re-serialise every message to the same CDR bytes).
# Venv: ${RZ_CACHE:-~/.cache/robustzero}/venv-bags (reused while the pins are unchanged).
# CARGO_TARGET_DIR is respected (scripts/test-all exports it). Every step is time-bounded.
set -euo pipefail
cd "$(dirname "$0")/../.."

RZ_CACHE="${RZ_CACHE:-$HOME/.cache/robustzero}"
VENV="$RZ_CACHE/venv-bags"
PINS="mcap==1.6.0 mcap-ros2-support==0.6.0 rosbags==0.11.9"

fail() { echo "20-bags-python: FAIL: $*" >&2; exit 1; }

PY=python3.11
command -v "$PY" >/dev/null 2>&1 || PY=python3
command -v "$PY" >/dev/null 2>&1 || fail "neither python3.11 nor python3 found"

if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$VENV/.rz-pins" 2>/dev/null)" != "$PINS" ]; then
  echo "20-bags-python: creating $VENV with $PY ($PINS)"
  rm -rf "$VENV"
  mkdir -p "$RZ_CACHE"
  timeout 120 "$PY" -m venv "$VENV" || fail "venv creation failed"
  # shellcheck disable=SC2086
  timeout 600 "$VENV/bin/pip" install --disable-pip-version-check -q $PINS \
    || fail "pip install $PINS failed"
  echo "$PINS" > "$VENV/.rz-pins"
fi

OUT="$(mktemp -d "${TMPDIR:-/tmp}/rz-bags-python.XXXXXX")"
trap 'rm -rf "$OUT"' EXIT

timeout 1200 cargo run -q -p rz_bags --example write_fixture_bag -- "$OUT" \
  || fail "write_fixture_bag failed"
# The venv's own python; clear ROS wheel bootstrap variables a parent venv may have set.
env -u LD_LIBRARY_PATH -u _ROS_WHEELS_BOOTSTRAP_COMPLETE \
  timeout 300 "$VENV/bin/python" rz_bags/tests/read_with_python.py "$OUT" \
  || fail "external readers disagree with the bag (see above)"
echo "20-bags-python: OK"
