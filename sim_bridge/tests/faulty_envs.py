"""Test-only gymnasium envs that fail on purpose (loaded into the bridge with env_modules)."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class FaultyEnv(gym.Env):
    """Counts steps; `step` raises at `explode_at`; `render` raises when `bad_render`."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, explode_at: int = 3, bad_render: bool = False, render_mode: str | None = None):
        self.observation_space = spaces.Box(-10.0, 10.0, (2,), np.float64)
        self.action_space = spaces.Discrete(2)
        self.explode_at, self.bad_render, self.render_mode = explode_at, bad_render, render_mode
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2), {}

    def step(self, action):
        self.t += 1
        if self.t >= self.explode_at:
            raise RuntimeError(f"boom at step {self.t}")
        return np.full(2, float(self.t)), 1.0, False, False, {}

    def render(self):
        if self.bad_render:
            raise RuntimeError("no renderer")
        return np.zeros((4, 4, 3), np.uint8)


gym.register("rz_test/Faulty-v0", entry_point=FaultyEnv)
