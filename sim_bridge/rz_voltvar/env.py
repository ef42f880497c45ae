"""VoltVarEnv: one IEEE feeder as a gymnasium environment with PowerGym's semantics
(shared/specs/ieee-voltvar-env.md): 24 hourly steps over one daily load profile; the agent sets
every capacitor, regulator tap and battery each hour; reward = losses + voltage violations +
control costs. Options, observation layout and deviations: sim_bridge/rz_voltvar/README.md.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .actions import ACTION_MODES, make_action_space, to_levels
from .circuit import NUM_TAPS, Circuit, CircuitError, tap_ratio
from .loadprofiles import HOURS, build_profiles, loadshape_dss
from .systems import MID_LEVEL, NUM_LEVELS, system_info, systems_dir

V_LOW, V_HIGH = 0.95, 1.05
DURATION_H = 1.0        # StepSize 3600 s
OBS_V_MAX, OBS_BAT_POWER = 2.0, 4.0


class VoltVarEnv(gym.Env):
    """Volt-var control on one feeder.

    Args:
        system: "13Bus", "34Bus", "123Bus" or "8500Node".
        action_mode: "hybrid" (Dict continuous + discrete, default), "box" or "levels"
            (see rz_voltvar.actions).
        profile: None: a profile drawn with the env's RNG at every reset (seeded by
            reset(seed=...)); an int: that profile at every reset; a sequence of ints: drawn
            among those. Every index must exist (0 <= idx < num_profiles), else ValueError.
        reward: "plain" (PowerGym's plain weights, what RobustZero uses) or "soc" (the `_soc`
            weights: an end-of-day penalty on |SOC - SOC0|).
        load_scale: multiplies every load profile (PowerGym's `_s<scale>` suffix).
        data_dir: folder holding the systems (default: rz_voltvar.systems.systems_dir()).

    reset(options={"profile": k}) uses profile k for that reset only.
    """

    metadata = {"render_modes": []}

    def __init__(self, system: str = "34Bus", action_mode: str = "hybrid",
                 profile: int | Sequence[int] | None = None, reward: str = "plain",
                 load_scale: float = 1.0, data_dir: str | Path | None = None) -> None:
        self.info_ = info = system_info(system)
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, not {action_mode!r}")
        if reward not in ("plain", "soc"):
            raise ValueError(f"reward must be 'plain' or 'soc', not {reward!r}")
        self.action_mode = action_mode
        self.weights = info.weights if reward == "plain" else info.soc_weights
        root = Path(data_dir) if data_dir is not None else systems_dir()
        self.circuit = Circuit(info, root)
        self.profiles = build_profiles(root, info.name, info.folder, len(self.circuit.loads),
                                       float(load_scale))
        self.profile_choices = self._check_profiles(profile)
        self.load_profile_source = self.profiles.source
        self.substitute_load_shapes = self.profiles.substitute
        bats = self.circuit.batteries
        self.max_kw = np.array([b.max_kw for b in bats])
        self.max_kwh = np.array([b.max_kwh for b in bats])
        self.kwh0 = np.array([b.initial_kwh for b in bats])
        self.soc0 = self.kwh0 / self.max_kwh
        # avail_kw[i, k]: battery i's setpoint at state k (positive = discharging)
        self.avail_kw = (np.arange(NUM_LEVELS) - MID_LEVEL)[None, :] * self.max_kw[:, None] / MID_LEVEL
        self._bat_rows = np.arange(len(bats))
        C, R, B = info.caps, info.regs, info.bats
        self.action_space = make_action_space(action_mode, C, R, B)
        # Physical envelopes, not clips (values are published as computed): voltages [0, 2] pu;
        # battery power / max_kw in [-4, 4] (Model 1 turns constant-impedance outside 0.9-1.1 pu,
        # so the actual power can exceed the setpoint: 1.3x was measured at 1.25 pu).
        low = np.r_[np.zeros(info.nodes), np.zeros(C), np.full(R, tap_ratio(0)),
                    np.tile([0.0, -OBS_BAT_POWER], B)].astype(np.float32)
        high = np.r_[np.full(info.nodes, OBS_V_MAX), np.ones(C), np.full(R, tap_ratio(NUM_TAPS)),
                     np.tile([1.0, OBS_BAT_POWER], B)].astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.t: int | None = None
        self.circuit.compile(loadshape_dss(self.circuit.shape_names, self.profiles.values[0]))

    # ----- profiles ---------------------------------------------------------------------------
    @property
    def num_profiles(self) -> int:
        return self.profiles.num_episodes

    def _check_index(self, idx: Any, what: str) -> int:
        if isinstance(idx, (bool, np.bool_)) or not isinstance(idx, (int, np.integer)):
            raise ValueError(f"{what} must be an integer profile index, not {idx!r}")
        if not 0 <= int(idx) < self.num_profiles:
            raise ValueError(f"{what} {int(idx)} does not exist: {self.info_.name} has "
                             f"{self.num_profiles} profiles (0..{self.num_profiles - 1})")
        return int(idx)

    def _check_profiles(self, profile: Any) -> np.ndarray:
        if profile is None:
            return np.arange(self.num_profiles)
        if isinstance(profile, (int, np.integer)) and not isinstance(profile, bool):
            return np.array([self._check_index(profile, "profile")])
        if isinstance(profile, Sequence) and not isinstance(profile, str) and len(profile) > 0:
            return np.array([self._check_index(p, "profile") for p in profile])
        raise ValueError(f"profile must be None, an index or a non-empty list of indices, not {profile!r}")

    # ----- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if getattr(self, "closed", False):
            raise RuntimeError(f"{self.info_.name}: reset() after close()")
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"profile"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)} (known: ['profile'])")
        if "profile" in options:
            idx = self._check_index(options["profile"], "options['profile']")
        elif len(self.profile_choices) == 1:
            idx = int(self.profile_choices[0])
        else:
            idx = int(self.np_random.choice(self.profile_choices))
        c, info = self.circuit, self.info_
        c.compile(loadshape_dss(c.shape_names, self.profiles.values[idx]))
        c.init_regulators(NUM_TAPS)
        self.cap = np.ones(info.caps, np.int64)        # closed after compile already
        self.tap = np.full(info.regs, NUM_TAPS, np.int64)
        self.bat_state = np.full(info.bats, MID_LEVEL, np.int64)
        self.kw_set = np.zeros(info.bats)
        for i in range(info.bats):
            c.set_battery_kw(i, 0.0)
        self.kwh = self.kwh0.copy()
        self.bat_kw = np.zeros(info.bats)               # actual terminal power (neg = discharging)
        if not c.solve_no_control():
            raise CircuitError(f"{info.name}: the reset power flow did not converge")
        self.profile, self.t = idx, 0
        return self._observation(c.voltages()), {
            "profile": idx, "num_profiles": self.num_profiles, "hour": c.hour,
            "load_shapes": self.load_profile_source, "substitute_load_shapes": self.substitute_load_shapes}

    def step(self, action: Any):
        if self.t is None:
            raise RuntimeError("step() before reset()")
        if self.t >= HOURS:
            raise RuntimeError(f"the episode ended after {HOURS} steps: call reset()")
        info_, c, w = self.info_, self.circuit, self.weights
        cap, tap, bat = to_levels(self.action_mode, action, info_.caps, info_.regs, info_.bats)
        state, kw_set = self._project(bat)
        # write only what changed (plain lists: cheaper than numpy for a handful of devices)
        for i, (new, old) in enumerate(zip(cap.tolist(), self.cap.tolist())):
            if new != old:
                c.set_cap(i, new)
        for i, (new, old) in enumerate(zip(tap.tolist(), self.tap.tolist())):
            if new != old:
                c.set_tap(i, new)
        for i, (new, old) in enumerate(zip(kw_set.tolist(), self.kw_set.tolist())):
            if new != old:
                c.set_battery_kw(i, new)
        converged = c.solve()
        self.t += 1
        v = c.voltages()
        if not np.all(np.isfinite(v)):
            raise CircuitError(f"{info_.name}: non-finite voltages at hour {self.t}")
        loss_kw, total_kw = c.losses_kw(), c.total_power_kw()
        self.bat_kw = c.battery_powers_kw()
        self.kwh = np.rint(np.clip(self.kwh + self.bat_kw * DURATION_H, 0.0, self.max_kwh))
        soc = self.kwh / self.max_kwh

        ratio = loss_kw / -total_kw if total_kw != 0 else np.inf
        power_reward = -w.power_w * float(np.clip(ratio, 0.0, 1.0))
        vol_reward = voltage_reward(v, c.bus_starts)
        cap_switches = int(np.abs(cap - self.cap).sum())
        tap_changes = int(np.abs(tap - self.tap).sum())
        discharge = float(np.sum(np.maximum(0.0, kw_set) / self.max_kw))
        soc_err = float(np.abs(soc - self.soc0).sum()) if self.t == HOURS else 0.0
        ctrl_cost = (w.cap_w * cap_switches + w.reg_w * tap_changes + w.dis_w * discharge
                     + w.soc_w * soc_err)
        reward = power_reward + vol_reward - ctrl_cost

        self.cap, self.tap, self.bat_state, self.kw_set = cap, tap, state, kw_set
        info = {"profile": self.profile, "hour": c.hour, "converged": converged,
                "power_loss_ratio": float(ratio), "power_reward": power_reward,
                "vol_reward": vol_reward, "ctrl_reward": -ctrl_cost,
                "cap_switches": cap_switches, "tap_changes": tap_changes,
                "discharge_cost": discharge, "soc_error": soc_err,
                "cap_status": cap.copy(), "tap_index": tap.copy(), "battery_state": state.copy(),
                "battery_kw_setpoint": kw_set.copy(), "battery_kw_actual": -self.bat_kw,
                "soc": soc.copy(), "v_min": float(v.min()), "v_max": float(v.max())}
        return self._observation(v), float(reward), self.t == HOURS, False, info

    def close(self) -> None:
        circuit = getattr(self, "circuit", None)
        if circuit is not None:
            circuit.close()
        self.closed, self.t = True, None

    # ----- internals --------------------------------------------------------------------------
    def _project(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower a discharging state / raise a charging one to the nearest level the stored
        energy allows this hour (a full battery cannot charge, an empty one cannot discharge)."""
        top = self.kwh / DURATION_H                     # most kW that can be discharged
        bottom = (self.kwh - self.max_kwh) / DURATION_H  # most negative kW that can be charged
        kw = self.avail_kw[self._bat_rows, state]
        if np.all((kw <= 0) | (kw <= top)) and np.all((kw >= 0) | (kw >= bottom)):
            return state, kw                            # the common case: all feasible
        state = state.copy()
        for i in range(len(state)):
            avail = self.avail_kw[i]
            while avail[state[i]] > 0 and avail[state[i]] > top[i]:
                state[i] -= 1
            while avail[state[i]] < 0 and avail[state[i]] < bottom[i]:
                state[i] += 1
        return state, self.avail_kw[self._bat_rows, state]

    def _observation(self, v: np.ndarray) -> np.ndarray:
        n, C, R = self.info_.nodes, self.info_.caps, self.info_.regs
        obs = np.empty(self.observation_space.shape, np.float32)
        obs[:n] = v
        obs[n:n + C] = self.cap
        obs[n + C:n + C + R] = tap_ratio(self.tap)
        obs[n + C + R::2] = self.kwh / self.max_kwh
        obs[n + C + R + 1::2] = -self.bat_kw / self.max_kw
        return obs


def voltage_reward(v: np.ndarray, bus_starts: np.ndarray) -> float:
    """Σ over buses of min(0, 1.05 - highest phase) + min(0, lowest phase - 0.95), in pu.

    `v` holds the node voltages grouped by bus; bus b's nodes start at bus_starts[b].
    """
    return float(np.sum(np.minimum(0.0, V_HIGH - np.maximum.reduceat(v, bus_starts)))
                 + np.sum(np.minimum(0.0, np.minimum.reduceat(v, bus_starts) - V_LOW)))
