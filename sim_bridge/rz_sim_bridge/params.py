"""The bridge's ROS parameters: names, defaults, and their validation."""
from __future__ import annotations

import json
from dataclasses import dataclass, fields
from typing import Any

from .envs import ACTION_TYPES, BridgeConfigError

MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class BridgeParams:
    """Values of the node's parameters (`--ros-args -p name:=value`); defaults are the ROS defaults."""

    env_id: str = "CartPole-v1"          # any gymnasium id; "module:Id" imports module first
    mode: str = "lockstep"               # lockstep | realtime
    seed: int = 0                        # seed of the first reset (later resets continue the RNG)
    max_episodes: int = 0                # exit after this many finished episodes (0: no limit)
    max_steps: int = 0                   # exit after this many steps in all (0: no limit)
    action_type: str = "auto"            # auto | continuous | discrete (highway-env: picks the action config)
    rate_hz: float = 50.0                # realtime: steps per second
    action_timeout_s: float = 5.0        # lockstep: republish after this, give up after twice this
    wait_for_agent_s: float = 30.0       # how long to wait for the agent to be discovered
    publish_images: bool = False         # publish rgb frames on `image` (sensor_msgs/Image, rgb8)
    image_rate_hz: float = 2.0           # at most this many frames per second (wall clock)
    env_kwargs: str = ""                 # JSON object passed to gym.make, e.g. '{"config": {...}}'
    env_modules: str = ""                # comma-separated modules to import (they register env ids)

    def env_kwargs_dict(self) -> dict[str, Any]:
        """`env_kwargs` parsed (empty string: no kwargs)."""
        if not self.env_kwargs.strip():
            return {}
        try:
            value = json.loads(self.env_kwargs)
        except json.JSONDecodeError as err:
            raise BridgeConfigError(f"env_kwargs is not valid JSON: {err}") from err
        if not isinstance(value, dict):
            raise BridgeConfigError("env_kwargs must be a JSON object")
        return value

    def module_list(self) -> list[str]:
        """`env_modules` split on commas."""
        return [m.strip() for m in self.env_modules.split(",") if m.strip()]

    def validate(self) -> None:
        """Raise BridgeConfigError for any value the bridge cannot run with."""
        if self.mode not in MODES:
            raise BridgeConfigError(f"mode must be one of {MODES}, not {self.mode!r}")
        if self.action_type not in ACTION_TYPES:
            raise BridgeConfigError(f"action_type must be one of {ACTION_TYPES}, not {self.action_type!r}")
        if self.max_episodes < 0 or self.max_steps < 0:
            raise BridgeConfigError("max_episodes and max_steps must be >= 0 (0: no limit)")
        if not self.rate_hz > 0:
            raise BridgeConfigError(f"rate_hz must be > 0, not {self.rate_hz}")
        if not self.action_timeout_s > 0:
            raise BridgeConfigError(f"action_timeout_s must be > 0, not {self.action_timeout_s}")
        if not self.wait_for_agent_s > 0:
            raise BridgeConfigError(f"wait_for_agent_s must be > 0, not {self.wait_for_agent_s}")
        if not self.image_rate_hz > 0:
            raise BridgeConfigError(f"image_rate_hz must be > 0, not {self.image_rate_hz}")
        if self.seed < 0:
            raise BridgeConfigError(f"seed must be >= 0, not {self.seed}")
        self.env_kwargs_dict()


def declare_and_read(node: Any) -> BridgeParams:
    """Declare every BridgeParams field as a ROS parameter on `node` and read the values.

    A value of the wrong type (e.g. `-p seed:=abc`) is a BridgeConfigError naming the parameter.
    Float parameters also accept integers (`-p rate_hz:=50`).
    """
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import ParameterException

    values: dict[str, Any] = {}
    for f in fields(BridgeParams):
        is_float = isinstance(f.default, float)
        try:
            value = node.declare_parameter(
                f.name, f.default, ParameterDescriptor(dynamic_typing=is_float)).value
        except (ParameterException, TypeError, ValueError) as err:
            raise BridgeConfigError(f"parameter {f.name}: expected {type(f.default).__name__} "
                                    f"(default {f.default!r}): {err}") from err
        if is_float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise BridgeConfigError(f"parameter {f.name}: expected a number, got {value!r}")
            value = float(value)
        values[f.name] = value
    params = BridgeParams(**values)
    params.validate()
    return params
