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

    Supported spaces: Box (continuous, flattened, any shape), Discrete, MultiDiscrete, MultiBinary.
    Rules (see README): each vector must have exactly the expected length (the unused one empty);
    NaN/Inf or a discrete index out of range makes the action invalid (the last valid action is
    held); finite continuous values outside the box are clipped to it and counted.
    """

    def __init__(self, space: spaces.Space) -> None:
        self.space = space
        if isinstance(space, spaces.Box):
            self.continuous_dim, self.discrete_dim = int(np.prod(space.shape)), 0
            self.low = np.broadcast_to(space.low, space.shape).astype(np.float64).ravel()
            self.high = np.broadcast_to(space.high, space.shape).astype(np.float64).ravel()
        elif isinstance(space, spaces.Discrete):
            self.continuous_dim, self.discrete_dim = 0, 1
            self.d_low, self.d_high = np.array([int(space.start)]), np.array([int(space.start + space.n - 1)])
        elif isinstance(space, spaces.MultiDiscrete):
            self.continuous_dim, self.discrete_dim = 0, int(space.nvec.size)
            start = np.zeros_like(space.nvec) if getattr(space, "start", None) is None else space.start
            self.d_low = np.asarray(start).ravel()
            self.d_high = (np.asarray(start) + space.nvec - 1).ravel()
        elif isinstance(space, spaces.MultiBinary):
            self.continuous_dim, self.discrete_dim = 0, int(np.prod(space.shape))
            self.d_low, self.d_high = np.zeros(self.discrete_dim, int), np.ones(self.discrete_dim, int)
        else:
            raise BridgeConfigError(f"action space {space} is not supported (Box, Discrete, "
                                    "MultiDiscrete, MultiBinary are)")

    def default_action(self) -> Any:
        """The action used before any valid one arrived: zero clipped into the box / lowest index."""
        if self.continuous_dim:
            return self._to_env_continuous(np.clip(np.zeros(self.continuous_dim), self.low, self.high))
        return self._to_env_discrete(self.d_low.copy())

    def _to_env_continuous(self, flat: np.ndarray) -> np.ndarray:
        return flat.reshape(self.space.shape).astype(self.space.dtype)

    def _to_env_discrete(self, idx: np.ndarray) -> Any:
        if isinstance(self.space, spaces.Discrete):
            return int(idx[0])
        return idx.reshape(self.space.shape).astype(self.space.dtype)

    def decide(self, continuous: Sequence[float], discrete: Sequence[int]) -> Decision:
        """Validate one Action's vectors; never raises."""
        if len(continuous) != self.continuous_dim or len(discrete) != self.discrete_dim:
            return Decision(None, False, False,
                            f"wrong length: continuous {len(continuous)} (expected {self.continuous_dim}),"
                            f" discrete {len(discrete)} (expected {self.discrete_dim})")
        if self.continuous_dim:
            values = np.asarray(continuous, dtype=np.float64)
            if not np.all(np.isfinite(values)):
                return Decision(None, False, False, "NaN/Inf in continuous")
            clipped_values = np.clip(values, self.low, self.high)
            clipped = bool(np.any(clipped_values != values))
            reason = f"outside the action box [{self.low.tolist()}, {self.high.tolist()}]" if clipped else ""
            return Decision(self._to_env_continuous(clipped_values), True, clipped, reason)
        idx = np.asarray(discrete, dtype=np.int64)
        if np.any(idx < self.d_low) or np.any(idx > self.d_high):
            return Decision(None, False, False,
                            f"discrete {idx.tolist()} outside [{self.d_low.tolist()}, {self.d_high.tolist()}]")
        return Decision(self._to_env_discrete(idx), True, False)

