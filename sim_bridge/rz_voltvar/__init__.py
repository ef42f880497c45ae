"""rz_voltvar: IEEE-feeder volt-var control environments (PowerGym semantics, our own code).

Importing this package registers the gymnasium ids (nothing else is imported until an env is
built; dss-python is needed only then):

| id | system | obs | action (hybrid: Dict continuous + discrete) |
|---|---|---|---|
| rz/IEEE13-v0   | 13Bus    | 48   | 4 continuous (3 regs, 1 battery)   + 2 caps  |
| rz/IEEE34-v0   | 34Bus    | 107  | 8 continuous (6 regs, 2 batteries) + 2 caps  |
| rz/IEEE123-v0  | 123Bus   | 297  | 11 continuous (7 regs, 4 batteries) + 4 caps |
| rz/IEEE8500-v0 | 8500Node | 8573 | 22 continuous (12 regs, 10 batteries) + 10 caps |

`rz/IEEE<n>Box-v0` is the same system with one flat Box(-1, 1, (C+R+B,)) action (the
RobustZero wrapper's layout, caps mapped to two levels), for agents that emit one box.
8500-node uses SUBSTITUTE load shapes (see loadprofiles.SUBSTITUTE_8500). Semantics, options
and deviations from PowerGym: sim_bridge/rz_voltvar/README.md.
"""
from __future__ import annotations

import gymnasium as gym

from .loadprofiles import SUBSTITUTE_8500

__all__ = ["ENV_IDS", "BOX_ENV_IDS", "SUBSTITUTE_8500", "register_envs"]

_SYSTEM_OF = {"13": "13Bus", "34": "34Bus", "123": "123Bus", "8500": "8500Node"}
ENV_IDS = {f"rz/IEEE{n}-v0": s for n, s in _SYSTEM_OF.items()}
BOX_ENV_IDS = {f"rz/IEEE{n}Box-v0": s for n, s in _SYSTEM_OF.items()}


def register_envs() -> None:
    """Register every id (idempotent: ids already registered are left alone)."""
    for ids, mode in ((ENV_IDS, "hybrid"), (BOX_ENV_IDS, "box")):
        for env_id, system in ids.items():
            if env_id not in gym.registry:
                # no max_episode_steps: the env ends its own 24-step day (terminated, not truncated)
                gym.register(env_id, entry_point="rz_voltvar.env:VoltVarEnv",
                             kwargs={"system": system, "action_mode": mode})


register_envs()
