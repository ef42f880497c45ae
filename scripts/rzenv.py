"""Where the Python scripts find the cache, the binaries and the venv: scripts/lib.sh for Python.

RZ_CACHE (default ~/.cache/robustzero), CARGO_TARGET_DIR (default $RZ_CACHE/target), the
binaries in $CARGO_TARGET_DIR/debug, the sim-bridge venv in ${RZ_VENV:-$RZ_CACHE/venv}.
"""

import os
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]


def cache() -> pathlib.Path:
    return pathlib.Path(os.environ.get("RZ_CACHE") or pathlib.Path.home() / ".cache/robustzero")


def target() -> pathlib.Path:
    return pathlib.Path(os.environ.get("CARGO_TARGET_DIR") or cache() / "target")


def bin_dir() -> pathlib.Path:
    return target() / "debug"


def rz_train() -> pathlib.Path:
    return bin_dir() / "rz_train"


def venv_python() -> pathlib.Path:
    return pathlib.Path(os.environ.get("RZ_VENV") or cache() / "venv") / "bin" / "python"
