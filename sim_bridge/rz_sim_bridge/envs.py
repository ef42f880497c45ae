"""Gymnasium side of the bridge: building an environment, flattening observations, and turning
an rz_msgs/Action's two vectors into a valid environment action.

Nothing here imports rclpy, so it is usable (and tested) without ROS.
"""
from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# Ids that need `import highway_env` before gym.make (gymnasium 1.x has no plugin autoload).
HIGHWAY_PREFIXES = ("highway", "intersection", "racetrack", "merge", "roundabout", "parking",
                    "two-way", "lane-keeping", "exit", "u-turn")
ACTION_TYPES = ("auto", "continuous", "discrete")


class BridgeConfigError(ValueError):
    """A parameter combination the bridge cannot run (reported at start-up, exit code 2)."""


def is_highway_env(env_id: str) -> bool:
    """True for highway-env ids (they take an action `config` and need highway_env imported)."""
    return env_id.split(":")[-1].startswith(HIGHWAY_PREFIXES)


def import_modules(names: Sequence[str]) -> None:
    """Import modules that register environments (e.g. a package with `rz/IEEE34-v0`)."""
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise BridgeConfigError(f"env_modules: cannot import {name!r}: {err}") from err


def make_env(env_id: str, action_type: str = "auto", render: bool = False,
             env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """Build `env_id`; for highway-env, `action_type` selects ContinuousAction/DiscreteMetaAction."""
    if action_type not in ACTION_TYPES:
        raise BridgeConfigError(f"action_type must be one of {ACTION_TYPES}, not {action_type!r}")
    kwargs = dict(env_kwargs or {})
    if render:
        kwargs["render_mode"] = "rgb_array"
        # MuJoCo's default GLFW backend needs a display; EGL renders headless (measured here)
        if not os.environ.get("DISPLAY"):
            os.environ.setdefault("MUJOCO_GL", "egl")
    if is_highway_env(env_id):
        import_modules(["highway_env"])
        if action_type != "auto":
            config = dict(kwargs.get("config", {}))
            config.setdefault("action", {"type": "ContinuousAction" if action_type == "continuous"
                                         else "DiscreteMetaAction"})
            kwargs["config"] = config
    try:
        env = gym.make(env_id, **kwargs)
    except Exception as err:  # noqa: BLE001 - any failure to build the env is a start-up error
        raise BridgeConfigError(f"gym.make({env_id!r}, {kwargs}) failed: "
                                f"{type(err).__name__}: {err}") from err
    adapter = ActionAdapter(env.action_space)
    if action_type != "auto" and adapter.continuous_dim and adapter.discrete_dim:
        raise BridgeConfigError(f"{env_id} has a hybrid action space {env.action_space} (both "
                                f"parts are used); action_type:={action_type} does not apply, use auto")
    if action_type == "continuous" and adapter.discrete_dim:
        raise BridgeConfigError(f"{env_id} has a discrete action space {env.action_space}; "
                                "action_type:=continuous is available only where the env has one")
    if action_type == "discrete" and adapter.continuous_dim:
        raise BridgeConfigError(f"{env_id} has a continuous action space {env.action_space}; "
                                "action_type:=discrete is available only where the env has one")
    return env


def flatten_observation(space: spaces.Space, obs: Any) -> list[float]:
    """Flatten any gymnasium observation to a list of floats (Discrete becomes one-hot)."""
    return np.asarray(spaces.flatten(space, obs), dtype=np.float64).ravel().tolist()


def flat_observation_size(space: spaces.Space) -> int:
    """Length of `flatten_observation` for this space."""
    return int(spaces.flatdim(space))


@dataclass
class Decision:
    """What the bridge does with one received Action."""

    action: Any            # the value passed to env.step
    valid: bool            # False: the held (last valid) action is used instead
    clipped: bool          # True: some continuous component was outside the box and was clipped
    reason: str = ""       # why it was invalid or clipped (for the rate-limited log)


class ActionAdapter:
    """Maps Action.continuous / Action.discrete onto one action space.

    Supported spaces: Box (continuous, flattened, any shape), Discrete, MultiDiscrete,
    MultiBinary, and Dict / Tuple of these (nested too): hybrid spaces. A hybrid space's
    `continuous` vector is the concatenation of its Box leaves (each flattened) and `discrete`
    the concatenation of its discrete leaves, both in the space's own order (Dict: the order of
    `space.spaces`, which gymnasium sorts by key; Tuple: by position).
    Rules (see README): each vector must have exactly the expected length (an unused one empty);
    NaN/Inf or a discrete index out of range makes the action invalid (the last valid action is
    held); finite continuous values outside the box are clipped to it and counted.
    """

    def __init__(self, space: spaces.Space) -> None:
        self.space = space
        self.leaves: list[tuple[spaces.Space, bool, int]] = []   # (leaf, is_box, size)
        self._collect(space)
        boxes = [leaf for leaf, is_box, _ in self.leaves if is_box]
        discs = [leaf for leaf, is_box, _ in self.leaves if not is_box]
        self.continuous_dim = sum(n for _, is_box, n in self.leaves if is_box)
        self.discrete_dim = sum(n for _, is_box, n in self.leaves if not is_box)
        if self.continuous_dim + self.discrete_dim == 0:
            raise BridgeConfigError(f"action space {space} has no action dimensions")
        flat = lambda parts: np.concatenate(parts) if parts else np.zeros(0)  # noqa: E731
        self.low = flat([np.broadcast_to(b.low, b.shape).astype(np.float64).ravel() for b in boxes])
        self.high = flat([np.broadcast_to(b.high, b.shape).astype(np.float64).ravel() for b in boxes])
        self.d_low = flat([_discrete_bounds(d)[0] for d in discs]).astype(np.int64)
        self.d_high = flat([_discrete_bounds(d)[1] for d in discs]).astype(np.int64)

    def _collect(self, space: spaces.Space) -> None:
        if isinstance(space, spaces.Dict):
            for sub in space.spaces.values():
                self._collect(sub)
        elif isinstance(space, spaces.Tuple):
            for sub in space.spaces:
                self._collect(sub)
        elif isinstance(space, spaces.Box):
            self.leaves.append((space, True, int(np.prod(space.shape))))
        elif isinstance(space, spaces.Discrete):
            self.leaves.append((space, False, 1))
        elif isinstance(space, (spaces.MultiDiscrete, spaces.MultiBinary)):
            self.leaves.append((space, False, int(np.prod(space.shape))))
        else:
            raise BridgeConfigError(f"action space {space} is not supported (Box, Discrete, "
                                    "MultiDiscrete, MultiBinary and Dict/Tuple of them are)")

    def default_action(self) -> Any:
        """The action used before any valid one arrived: zero clipped into the box / lowest index."""
        return self._assemble(np.clip(np.zeros(self.continuous_dim), self.low, self.high),
                              self.d_low.copy())

    def _assemble(self, cont: np.ndarray, disc: np.ndarray) -> Any:
        """The env action from flat validated vectors (consumed leaf by leaf, in order)."""
        pos = [0, 0]

        def build(space: spaces.Space) -> Any:
            if isinstance(space, spaces.Dict):
                return {key: build(sub) for key, sub in space.spaces.items()}
            if isinstance(space, spaces.Tuple):
                return tuple(build(sub) for sub in space.spaces)
            is_box = isinstance(space, spaces.Box)
            n = int(np.prod(space.shape)) if space.shape else 1
            src, k = (cont, 0) if is_box else (disc, 1)
            part = src[pos[k]:pos[k] + n]
            pos[k] += n
            if isinstance(space, spaces.Discrete):
                return int(part[0])
            return part.reshape(space.shape).astype(space.dtype)

        return build(self.space)

    def decide(self, continuous: Sequence[float], discrete: Sequence[int]) -> Decision:
        """Validate one Action's vectors; never raises."""
        if len(continuous) != self.continuous_dim or len(discrete) != self.discrete_dim:
            return Decision(None, False, False,
                            f"wrong length: continuous {len(continuous)} (expected {self.continuous_dim}),"
                            f" discrete {len(discrete)} (expected {self.discrete_dim})")
        values = np.asarray(continuous, dtype=np.float64).reshape(self.continuous_dim)
        if not np.all(np.isfinite(values)):
            return Decision(None, False, False, "NaN/Inf in continuous")
        idx = np.asarray(discrete, dtype=np.int64).reshape(self.discrete_dim)
        if np.any(idx < self.d_low) or np.any(idx > self.d_high):
            return Decision(None, False, False,
                            f"discrete {idx.tolist()} outside [{self.d_low.tolist()}, {self.d_high.tolist()}]")
        clipped_values = np.clip(values, self.low, self.high)
        clipped = bool(np.any(clipped_values != values))
        reason = f"outside the action box [{self.low.tolist()}, {self.high.tolist()}]" if clipped else ""
        return Decision(self._assemble(clipped_values, idx), True, clipped, reason)


def _discrete_bounds(space: spaces.Space) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest index of each flattened dimension of a discrete leaf."""
    if isinstance(space, spaces.Discrete):
        return np.array([int(space.start)]), np.array([int(space.start + space.n - 1)])
    if isinstance(space, spaces.MultiDiscrete):
        start = np.zeros_like(space.nvec) if getattr(space, "start", None) is None else space.start
        return np.asarray(start).ravel(), (np.asarray(start) + space.nvec - 1).ravel()
    n = int(np.prod(space.shape))
    return np.zeros(n, np.int64), np.ones(n, np.int64)
