"""The IEEE volt-var environments (rz_voltvar) without ROS: dimensions and devices, a reward
computed by hand from independent engine reads, device physics (taps, batteries), the 24-step
day, determinism, and bad actions as clear errors."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rz_voltvar  # noqa: F401 - registers the ids
from rz_voltvar.actions import InvalidActionError, from_levels
from rz_voltvar.env import VoltVarEnv, voltage_reward

# id, obs dim, (C, R, B), capacitors, regulators (in action order)
SYSTEMS = [
    ("rz/IEEE13-v0", 48, (2, 3, 1), ["cap1", "cap2"], ["reg1", "reg2", "reg3"]),
    ("rz/IEEE34-v0", 107, (2, 6, 2), ["c844", "c848"],
     ["reg1a", "reg1b", "reg1c", "reg2a", "reg2b", "reg2c"]),
    ("rz/IEEE123-v0", 297, (4, 7, 4), ["c83", "c88a", "c90b", "c92c"],
     ["reg1a", "reg2a", "reg3a", "reg4a", "reg3c", "reg4b", "reg4c"]),
    ("rz/IEEE8500-v0", 8573, (10, 12, 10),
     ["capbank2a", "capbank2b", "capbank2c", "capbank1a", "capbank1b", "capbank1c",
      "capbank0a", "capbank0b", "capbank0c", "capbank3"],
     ["feeder_rega", "feeder_regb", "feeder_regc", "vreg2_a", "vreg2_b", "vreg2_c",
      "vreg3_a", "vreg3_b", "vreg3_c", "vreg4_a", "vreg4_b", "vreg4_c"]),
]


def levels(env, cap=1, tap=16, bat=16):
    """A hybrid action applying the same level to every device of a kind (arrays also work)."""
    i = env.unwrapped.info_
    return from_levels("hybrid", np.broadcast_to(cap, i.caps), np.broadcast_to(tap, i.regs),
                       np.broadcast_to(bat, i.bats))


@pytest.mark.parametrize("env_id,obs_dim,counts,caps,regs", SYSTEMS)
def test_dimensions_and_devices(env_id, obs_dim, counts, caps, regs):
    C, R, B = counts
    env = gym.make(env_id, profile=0)
    u = env.unwrapped
    assert env.observation_space.shape == (obs_dim,)
    assert env.action_space["continuous"].shape == (R + B,)
    assert list(env.action_space["discrete"].nvec) == [2] * C
    assert u.circuit.caps == caps and u.circuit.regs == regs and len(u.circuit.batteries) == B
    obs, info = env.reset(seed=0)
    assert obs.shape == (obs_dim,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    n = obs_dim - C - R - 2 * B
    # reset state: every cap closed, every tap at 1.1, batteries full and idle
    np.testing.assert_array_equal(obs[n:n + C], 1.0)
    np.testing.assert_allclose(obs[n + C:n + C + R], 1.1, rtol=1e-6)
    np.testing.assert_array_equal(obs[n + C + R:], np.tile([1.0, 0.0], B))
    assert info["substitute_load_shapes"] == (env_id == "rz/IEEE8500-v0")
    obs, reward, term, trunc, _ = env.step(env.action_space.sample())
    assert obs.shape == (obs_dim,) and np.isfinite(reward) and not term and not trunc
    env.close()


def test_box_and_levels_modes_have_the_documented_spaces():
    box = gym.make("rz/IEEE34Box-v0")
    assert box.action_space.shape == (10,) and box.observation_space.shape == (107,)
    lv = gym.make("rz/IEEE34-v0", action_mode="levels")
    assert list(lv.action_space.nvec) == [2, 2] + [33] * 8
    for env in (box, lv):
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.close()


def test_reward_of_one_13bus_step_by_hand():
    env = VoltVarEnv("13Bus", profile=0)
    env.reset(seed=0)
    # cap1 opened (1 switch), taps 32 -> 30, 32, 20 (2 + 0 + 12 = 14 tap moves), battery state
    # 20 = 4 * 200/16 = 50 kW discharging (the battery is full: allowed)
    _, reward, _, _, info = env.step(from_levels("hybrid", [0, 1], [30, 32, 20], [20]))
    assert (info["cap_switches"], info["tap_changes"]) == (1, 14)
    assert info["discharge_cost"] == 50 / 200
    # independent reads: the per-bus loop, the circuit totals, the devices as the engine has them
    ckt = env.circuit.ckt
    ckt.Capacitors.Name = "cap1"
    assert list(ckt.Capacitors.States) == [0]
    ckt.Transformers.Name = "reg3"
    assert ckt.Transformers.Tap == pytest.approx(0.9 + 20 * 0.00625)
    ckt.Generators.Name = "batt1"
    assert (ckt.Generators.kW, ckt.Generators.kvar) == pytest.approx((50.0, 50.0 / 0.95))
    vol = 0.0
    for bus in ckt.AllBusNames:
        mags = np.asarray(ckt.Buses(bus).puVmagAngle)[::2]
        vol += min(0.0, 1.05 - mags.max()) + min(0.0, mags.min() - 0.95)
    ratio = (ckt.Losses[0] / 1000) / -ckt.TotalPower[0]
    by_hand = -10 * min(max(ratio, 0.0), 1.0) + vol - (1 / 33 * 1 + 1 / 33 * 14 + 6 / 33 * 0.25)
    assert reward == pytest.approx(by_hand, rel=1e-12, abs=1e-12)
    assert info["vol_reward"] == pytest.approx(vol, abs=1e-12)
    assert info["power_loss_ratio"] == pytest.approx(ratio, rel=1e-12)
    env.close()


def test_voltage_reward_counts_each_bus_once():
    # bus 0: phases 1.06, 1.07, 0.94 -> (1.05 - 1.07) + (0.94 - 0.95); bus 1: inside the band
    v = np.array([1.06, 1.07, 0.94, 1.0, 0.96])
    assert voltage_reward(v, np.array([0, 3])) == pytest.approx(-0.02 - 0.01)


def test_observation_voltages_are_in_the_documented_order():
    env = VoltVarEnv("13Bus", profile=0)
    obs, _ = env.reset(seed=0)
    ckt = env.circuit.ckt
    loop = np.concatenate([np.asarray(ckt.Buses(b).puVmagAngle)[::2] for b in ckt.AllBusNames])
    np.testing.assert_array_equal(obs[:41], loop.astype(np.float32))
    env.close()


def test_raising_taps_raises_downstream_voltage():
    env = VoltVarEnv("34Bus", profile=0)
    means, downstream = [], []
    for tap in (0, 8, 16, 24, 32):
        env.reset(seed=0)
        obs, *_ = env.step(levels(env, tap=tap))
        ckt = env.circuit.ckt
        means.append(float(obs[:95].mean()))
        downstream.append(np.mean(np.asarray(ckt.Buses("850").puVmagAngle)[::2]))  # after reg1
    assert np.all(np.diff(means) > 0), means
    assert np.all(np.diff(downstream) > 0), downstream
    assert means[0] < 0.95 < 1.05 < means[-1]
    env.close()


def test_empty_battery_cannot_discharge_and_full_cannot_charge():
    env = VoltVarEnv("13Bus", profile=0)
    env.reset(seed=0)
    # full at reset: a charge request (state 0 = -200 kW) is raised to idle
    _, _, _, _, info = env.step(levels(env, bat=0))
    assert info["battery_state"][0] == 16 and info["battery_kw_setpoint"][0] == 0.0
    assert info["soc"][0] == 1.0
    # discharge at full power until empty (the setpoint never exceeds what is stored)
    for _ in range(20):
        kwh = env.kwh[0]
        _, _, _, _, info = env.step(levels(env, bat=32))
        assert info["battery_kw_setpoint"][0] <= kwh
        if info["soc"][0] == 0.0:
            break
    assert info["soc"][0] == 0.0
    _, _, _, _, info = env.step(levels(env, bat=32))
    assert info["battery_state"][0] == 16 and info["battery_kw_setpoint"][0] == 0.0
    assert info["soc"][0] == 0.0 and abs(info["battery_kw_actual"][0]) < 1e-6
    # an empty battery can charge
    _, _, _, _, info = env.step(levels(env, bat=0))
    assert info["battery_kw_setpoint"][0] == -200.0 and info["soc"][0] > 0.0
    env.close()


def test_partial_discharge_is_lowered_to_the_nearest_feasible_level():
    env = VoltVarEnv("13Bus", profile=0)
    env.reset(seed=0)
    env.kwh[:] = 100.0                     # 100 kWh left: at most 100 kW for one hour
    state, kw = env._project(np.array([32]))
    assert state[0] == 24 and kw[0] == 100.0
    env.kwh[:] = 990.0                     # 10 kWh of room: at most 10 kW of charging
    state, kw = env._project(np.array([0]))
    assert state[0] == 16 and kw[0] == 0.0  # one level is 12.5 kW > 10: idle is the nearest
    env.close()


def test_24_steps_then_done():
    env = gym.make("rz/IEEE13-v0")
    env.reset(seed=1)
    for t in range(1, 25):
        _, _, term, trunc, info = env.step(env.action_space.sample())
        assert info["hour"] == t and term == (t == 24) and not trunc
    with pytest.raises(RuntimeError, match="24 steps"):
        env.step(env.action_space.sample())
    env.reset()
    env.step(env.action_space.sample())
    env.close()


def _episode(env, seed):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    rewards = []
    for _ in range(24):
        obs, r, *_ = env.step(env.action_space.sample())
        out.append(obs)
        rewards.append(r)
    return info["profile"], np.array(out), rewards


def test_same_seed_same_episode():
    a, b = gym.make("rz/IEEE34-v0"), gym.make("rz/IEEE34-v0")
    pa, obs_a, ra = _episode(a, 11)
    _episode(b, 3)                          # history must not matter (every reset recompiles)
    pb, obs_b, rb = _episode(b, 11)
    assert pa == pb and ra == rb
    np.testing.assert_array_equal(obs_a, obs_b)
    profiles = {_episode(a, s)[0] for s in range(6)}
    assert len(profiles) > 1, "the profile is drawn per reset"
    a.close()
    b.close()


def test_profile_choice_is_validated():
    env = VoltVarEnv("34Bus", profile=15)
    assert env.reset(seed=0)[1]["profile"] == 15
    assert env.reset(options={"profile": 2})[1]["profile"] == 2
    for bad in (16, -1, 2.0, True, "3"):
        with pytest.raises(ValueError, match="profile"):
            env.reset(options={"profile": bad})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"profil": 1})
    env.close()
    with pytest.raises(ValueError, match="16 does not exist: 34Bus has 16 profiles"):
        VoltVarEnv("34Bus", profile=16)
    with pytest.raises(ValueError, match="profile"):
        VoltVarEnv("34Bus", profile=[])
    some = VoltVarEnv("34Bus", profile=[4, 9])
    assert {some.reset(seed=s)[1]["profile"] for s in range(8)} == {4, 9}
    some.close()


@pytest.mark.parametrize("action,match", [
    ({"continuous": [0.0] * 3, "discrete": [1, 1]}, r"continuous: expected shape \(4,\)"),
    ({"continuous": [0.0] * 4, "discrete": [1]}, r"discrete: expected shape \(2,\)"),
    ({"continuous": [0.0, float("nan"), 0.0, 0.0], "discrete": [1, 1]}, r"continuous\[1\].*NaN"),
    ({"continuous": [0.0, 0.0, float("inf"), 0.0], "discrete": [1, 1]}, r"continuous\[2\].*NaN/Inf"),
    ({"continuous": [0.0, 0.0, 0.0, 1.5], "discrete": [1, 1]}, r"continuous\[3\] = 1.5 is outside"),
    ({"continuous": [-1.01, 0.0, 0.0, 0.0], "discrete": [1, 1]}, r"continuous\[0\].*outside"),
    ({"continuous": [0.0] * 4, "discrete": [1, 2]}, r"discrete\[1\] = 2 is outside \[0, 1\]"),
    ({"continuous": [0.0] * 4, "discrete": [0.5, 1]}, r"discrete\[0\] = 0.5 is not an integer"),
    ({"continuous": [0.0] * 4, "discrete": [float("nan"), 1]}, r"discrete\[0\].*not an integer"),
    ({"continuous": [0.0] * 4}, "expected a dict with keys"),
    ([0.0] * 6, "expected a dict with keys"),
    ({"continuous": "abc", "discrete": [1, 1]}, "continuous: expected 4 numbers"),
])
def test_bad_hybrid_actions_are_clear_errors(action, match):
    env = VoltVarEnv("13Bus", profile=0)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=match):
        env.step(action)
    assert env.t == 0                       # nothing was applied
    env.step(levels(env))
    env.close()


def test_bad_box_and_levels_actions_are_clear_errors():
    box = VoltVarEnv("13Bus", action_mode="box", profile=0)
    box.reset(seed=0)
    for action, match in (([0.0] * 5, r"expected shape \(6,\)"), ([2.0] + [0.0] * 5, "outside"),
                          ([float("nan")] + [0.0] * 5, "NaN")):
        with pytest.raises(InvalidActionError, match=match):
            box.step(action)
    # caps: a > 0 closed, a <= 0 open (two levels)
    _, _, _, _, info = box.step(np.array([0.0, 0.01, 1, 1, 1, 0], np.float32))
    assert list(info["cap_status"]) == [0, 1] and list(info["tap_index"]) == [32] * 3
    box.close()
    lv = VoltVarEnv("13Bus", action_mode="levels", profile=0)
    lv.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"action\[5\] = 33 is outside \[0, 32\]"):
        lv.step([1, 1, 16, 16, 16, 33])
    with pytest.raises(InvalidActionError, match=r"action\[0\] = 2 is outside \[0, 1\]"):
        lv.step([2, 1, 16, 16, 16, 16])
    lv.close()


def test_bad_construction_arguments_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown system"):
        VoltVarEnv("14Bus")
    with pytest.raises(ValueError, match="action_mode"):
        VoltVarEnv("13Bus", action_mode="hybird")
    with pytest.raises(ValueError, match="reward"):
        VoltVarEnv("13Bus", reward="soc2")
    with pytest.raises(ValueError, match="load_scale"):
        VoltVarEnv("13Bus", load_scale=0.0)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        VoltVarEnv("13Bus", data_dir=tmp_path)
    env = VoltVarEnv("13Bus")
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(levels(env))
    env.reset(seed=0)
    env.close()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(levels(env))
    with pytest.raises(RuntimeError, match="after close"):
        env.reset()


def test_soc_variant_penalises_the_end_of_day_soc():
    env = VoltVarEnv("13Bus", profile=0, reward="soc")
    env.reset(seed=0)
    for t in range(24):
        _, _, _, _, info = env.step(levels(env, bat=32 if t == 0 else 16))
    assert info["soc_error"] == pytest.approx(1.0 - info["soc"][0])
    assert info["soc_error"] > 0
    env.close()
