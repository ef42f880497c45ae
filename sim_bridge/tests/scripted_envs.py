"""Test-only gymnasium envs with known behaviour, for the Rust vector-env worker tests
(rz_gym/tests/worker.rs, loaded with ``--env-modules scripted_envs`` and this folder on
PYTHONPATH) and the bridge's own tests.

- ``rz_test/Scripted-v0``: episode j lasts ``lengths[j % len(lengths)]`` steps and ends
  *terminated*, unless the 4-step time limit cuts it first (*truncated*). Observation
  ``[episode index, step in episode]``, reward ``10 * episode + step``. Episodes count per sub-env
  from its seeded reset, so the Rust side can check every autoreset boundary exactly.
- ``rz_test/Hybrid-v0``: Dict action ``{"a": Box(-2, 2, (2,)), "b": Discrete(3, start=1)}`` and
  Dict observation ``{"x": Box(2), "y": Discrete(3)}``; the observation echoes the last action
  (``x = a``, ``y = b - 1``), so the action mapping can be checked through it.
- ``rz_test/Crash-v0``: the process dies (``os._exit(3)``) at step 3.
- ``rz_test/Hang-v0``: step 2 never returns.
- ``rz_test/Image-v0``, ``rz_test/Unbounded-v0``, ``rz_test/Text-v0``: unsupported spaces.
"""
from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class ScriptedEnv(gym.Env):
    """Episodes of scripted lengths; see the module docstring."""

    def __init__(self, lengths=(3, 6, 2)):
        self.observation_space = spaces.Box(-1e6, 1e6, (2,), np.float64)
        self.action_space = spaces.Discrete(2)
        self.lengths, self.episode, self.t = list(lengths), -1, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.episode = -1
        self.episode += 1
        self.t = 0
        return np.array([self.episode, 0.0]), {}

    def step(self, action):
        self.t += 1
        end = self.t >= self.lengths[self.episode % len(self.lengths)]
        return np.array([self.episode, float(self.t)]), float(10 * self.episode + self.t), end, False, {}


class HybridEnv(gym.Env):
    """Echoes a Dict action into a Dict observation."""

    def __init__(self):
        self.action_space = spaces.Dict({"a": spaces.Box(-2.0, 2.0, (2,), np.float32),
                                         "b": spaces.Discrete(3, start=1)})
        self.observation_space = spaces.Dict({"x": spaces.Box(-2.0, 2.0, (2,), np.float32),
                                              "y": spaces.Discrete(3)})

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return {"x": np.zeros(2, np.float32), "y": 0}, {}

    def step(self, action):
        obs = {"x": np.asarray(action["a"], np.float32), "y": int(action["b"]) - 1}
        return obs, 0.0, False, False, {}


class CrashEnv(gym.Env):
    """Dies at step 3."""

    def __init__(self):
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float64)
        self.action_space = spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1), {}

    def step(self, action):
        self.t += 1
        if self.t >= 3:
            os._exit(3)
        return np.zeros(1), 0.0, False, False, {}


class HangEnv(CrashEnv):
    """Hangs at step 2."""

    def step(self, action):
        self.t += 1
        if self.t >= 2:
            time.sleep(3600)
        return np.zeros(1), 0.0, False, False, {}


class SpaceEnv(gym.Env):
    """An env with the given spaces (never stepped)."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


gym.register("rz_test/Scripted-v0", entry_point=ScriptedEnv, max_episode_steps=4)
gym.register("rz_test/Hybrid-v0", entry_point=HybridEnv, max_episode_steps=1000)
gym.register("rz_test/Crash-v0", entry_point=CrashEnv)
gym.register("rz_test/Hang-v0", entry_point=HangEnv)
gym.register("rz_test/Image-v0", entry_point=lambda: SpaceEnv(
    spaces.Box(0, 255, (8, 8, 3), np.uint8), spaces.Discrete(2)))
gym.register("rz_test/Unbounded-v0", entry_point=lambda: SpaceEnv(
    spaces.Box(-1.0, 1.0, (2,)), spaces.Box(-np.inf, np.inf, (2,))))
gym.register("rz_test/Text-v0", entry_point=lambda: SpaceEnv(spaces.Text(8), spaces.Discrete(2)))
