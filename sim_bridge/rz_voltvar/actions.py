"""Action spaces of the volt-var environments and their strict mapping to device levels.

Device order everywhere: capacitors (C), then regulators (R), then batteries (B), each in the
circuit's order (see README). A device "level" is what the simulator applies: capacitor status
0 (open) / 1 (closed); tap index 0..32 (ratio 0.9 + 0.00625 * index); battery state 0..32
(kW = (state - 16) * max_kw / 16, positive = discharging, 16 = idle).

Modes:
- "hybrid" (default; the paper's action space): Dict(continuous=Box(-1, 1, (R+B,)),
  discrete=MultiDiscrete([2] * C)). A continuous value a maps to level rint(16 * (a + 1)) in
  0..32 (numpy rounds halves to even, like Python's round in the RobustZero wrapper).
- "box": one Box(-1, 1, (C+R+B,)) in the RobustZero wrapper's layout. Regulators and batteries
  map as above; a capacitor is closed iff a > 0. (The wrapper maps capacitors to THREE levels
  round(a + 1) in {0, 1, 2}, although a capacitor has two and OpenDSS treats status 2 as open;
  this package uses two levels: a > 0 closed, a <= 0 open.)
- "levels": MultiDiscrete([2] * C + [33] * (R + B)): the levels themselves (PowerGym's own).

Bad actions are never clipped or coerced: wrong type, shape or length, NaN/Inf, a continuous
value outside [-1, 1], or a discrete value that is not an integer in range raise
InvalidActionError (a ValueError) naming the part and index.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from .systems import MID_LEVEL, NUM_LEVELS

ACTION_MODES = ("hybrid", "box", "levels")
HYBRID_KEYS = ("continuous", "discrete")


class InvalidActionError(ValueError):
    """An action the environment refuses (see the module docstring)."""


def make_action_space(mode: str, caps: int, regs: int, bats: int) -> spaces.Space:
    """The gymnasium space of `mode` for C caps, R regulators and B batteries."""
    if mode == "hybrid":
        return spaces.Dict({"continuous": spaces.Box(-1.0, 1.0, (regs + bats,), np.float32),
                            "discrete": spaces.MultiDiscrete([2] * caps)})
    if mode == "box":
        return spaces.Box(-1.0, 1.0, (caps + regs + bats,), np.float32)
    if mode == "levels":
        return spaces.MultiDiscrete([2] * caps + [NUM_LEVELS] * (regs + bats))
    raise ValueError(f"action_mode must be one of {ACTION_MODES}, not {mode!r}")


def level_of(values: np.ndarray) -> np.ndarray:
    """Continuous values in [-1, 1] -> levels 0..32 (rint(16 * (a + 1)))."""
    return np.rint(MID_LEVEL * (np.asarray(values, dtype=np.float64) + 1.0)).astype(np.int64)


def value_of_level(levels: np.ndarray) -> np.ndarray:
    """The continuous value that maps exactly to each level (level / 16 - 1)."""
    return np.asarray(levels, dtype=np.float64) / MID_LEVEL - 1.0


def _float_vector(x: Any, n: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InvalidActionError(f"{what}: expected {n} numbers, got {x!r}") from err
    if arr.shape != (n,):
        raise InvalidActionError(f"{what}: expected shape ({n},), got {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise InvalidActionError(f"{what}[{bad[0]}] is {arr[bad[0]]} (NaN/Inf)")
    bad = np.flatnonzero((arr < -1.0) | (arr > 1.0))
    if bad.size:
        raise InvalidActionError(f"{what}[{bad[0]}] = {arr[bad[0]]} is outside [-1, 1]")
    return arr


def _int_vector(x: Any, high: np.ndarray, what: str) -> np.ndarray:
    n = len(high)
    raw = np.asarray(x)
    if raw.shape != (n,):
        raise InvalidActionError(f"{what}: expected shape ({n},), got {raw.shape}")
    if raw.dtype.kind == "f":
        bad = np.flatnonzero(~np.isfinite(raw) | (raw != np.round(raw)))
        if bad.size:
            raise InvalidActionError(f"{what}[{bad[0]}] = {raw[bad[0]]} is not an integer")
    elif raw.dtype.kind not in "iub":
        raise InvalidActionError(f"{what}: expected integers, got dtype {raw.dtype}")
    arr = raw.astype(np.int64)
    bad = np.flatnonzero((arr < 0) | (arr > high))
    if bad.size:
        raise InvalidActionError(f"{what}[{bad[0]}] = {arr[bad[0]]} is outside [0, {high[bad[0]]}]")
    return arr


def to_levels(mode: str, action: Any, caps: int, regs: int, bats: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate `action` and return (cap statuses, tap indices, battery states) as int64."""
    if mode == "hybrid":
        if not isinstance(action, Mapping) or set(action) != set(HYBRID_KEYS):
            keys = sorted(action) if isinstance(action, Mapping) else type(action).__name__
            raise InvalidActionError(f"hybrid action: expected a dict with keys {list(HYBRID_KEYS)}, "
                                     f"got {keys}")
        cont = level_of(_float_vector(action["continuous"], regs + bats, "continuous"))
        cap = _int_vector(action["discrete"], np.ones(caps, np.int64), "discrete")
        return cap, cont[:regs], cont[regs:]
    if mode == "box":
        a = _float_vector(action, caps + regs + bats, "action")
        lv = level_of(a[caps:])
        return (a[:caps] > 0).astype(np.int64), lv[:regs], lv[regs:]
    if mode == "levels":
        high = np.array([1] * caps + [NUM_LEVELS - 1] * (regs + bats), np.int64)
        lv = _int_vector(action, high, "action")
        return lv[:caps], lv[caps:caps + regs], lv[caps + regs:]
    raise ValueError(f"action_mode must be one of {ACTION_MODES}, not {mode!r}")


def from_levels(mode: str, cap: np.ndarray, tap: np.ndarray, bat: np.ndarray) -> Any:
    """The action of `mode` that applies exactly these levels (inverse of to_levels)."""
    cap, tap, bat = (np.asarray(x, dtype=np.int64) for x in (cap, tap, bat))
    if mode == "hybrid":
        return {"continuous": value_of_level(np.r_[tap, bat]).astype(np.float32),
                "discrete": cap.copy()}
    if mode == "box":
        caps_a = np.where(cap > 0, 1.0, -1.0)
        return np.r_[caps_a, value_of_level(np.r_[tap, bat])].astype(np.float32)
    if mode == "levels":
        return np.r_[cap, tap, bat].astype(np.int64)
    raise ValueError(f"action_mode must be one of {ACTION_MODES}, not {mode!r}")
