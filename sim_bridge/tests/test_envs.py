"""The gymnasium side without ROS: every supported env id builds and flattens to its documented
length, and the action rules (length, NaN, range, clipping) hold."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from rz_sim_bridge.envs import ActionAdapter, BridgeConfigError, flatten_observation, make_env

# (env id, flat observation length, action space) as documented in sim_bridge/README.md
DOCUMENTED = [
    ("CartPole-v1", 4, "Discrete(2)"),
    ("Pendulum-v1", 3, "Box(-2.0, 2.0, (1,), float32)"),
    ("Hopper-v5", 11, "Box(-1.0, 1.0, (3,), float32)"),
    ("Walker2d-v5", 17, "Box(-1.0, 1.0, (6,), float32)"),
    ("HalfCheetah-v5", 17, "Box(-1.0, 1.0, (6,), float32)"),
    ("Ant-v5", 105, "Box(-1.0, 1.0, (8,), float32)"),
    ("highway-fast-v0", 25, "Discrete(5)"),
    ("intersection-v0", 105, "Discrete(3)"),
    ("racetrack-v0", 288, "Box(-1.0, 1.0, (1,), float32)"),
]


@pytest.mark.parametrize("env_id,length,action_space", DOCUMENTED)
def test_documented_observation_length_and_action_space(env_id, length, action_space):
    env = make_env(env_id)
    obs, _ = env.reset(seed=0)
    flat = flatten_observation(env.observation_space, obs)
    assert len(flat) == length
    assert all(isinstance(v, float) for v in flat)
    assert str(env.action_space) == action_space
    env.step(ActionAdapter(env.action_space).default_action())
    env.close()


def test_highway_action_type_selects_the_action_config():
    cont = make_env("highway-fast-v0", action_type="continuous")
    assert isinstance(cont.action_space, spaces.Box) and cont.action_space.shape == (2,)
    cont = make_env("intersection-v0", action_type="continuous")
    assert isinstance(cont.action_space, spaces.Box) and cont.action_space.shape == (2,)
    disc = make_env("highway-fast-v0", action_type="discrete")
    assert str(disc.action_space) == "Discrete(5)"


def test_racetrack_discrete_is_a_clear_error():
    # highway-env 1.12.1: racetrack-v0 with DiscreteMetaAction fails inside its reset
    # ('functools.partial' object has no attribute 'make_on_lane'); documented in the README.
    with pytest.raises(BridgeConfigError, match="racetrack-v0.*make_on_lane"):
        make_env("racetrack-v0", action_type="discrete")


@pytest.mark.parametrize("env_id,action_type", [("CartPole-v1", "continuous"),
                                                ("Pendulum-v1", "discrete"),
                                                ("CartPole-v1", "hybrid")])
def test_impossible_action_type_is_a_clear_error(env_id, action_type):
    with pytest.raises(BridgeConfigError, match="action_type"):
        make_env(env_id, action_type=action_type)


def test_unknown_env_id_is_a_clear_error():
    with pytest.raises(BridgeConfigError, match="No-Such-Env-v0"):
        make_env("No-Such-Env-v0")


def test_box_rules():
    a = ActionAdapter(spaces.Box(-2.0, 2.0, (2,), np.float32))
    ok = a.decide([0.5, -1.0], [])
    assert ok.valid and not ok.clipped and ok.action.dtype == np.float32
    np.testing.assert_array_equal(ok.action, [0.5, -1.0])
    clipped = a.decide([5.0, -1.0], [])
    assert clipped.valid and clipped.clipped
    np.testing.assert_array_equal(clipped.action, [2.0, -1.0])
    for cont, disc in [([float("nan"), 0.0], []), ([float("inf"), 0.0], []), ([0.0], []),
                       ([0.0, 0.0, 0.0], []), ([0.0, 0.0], [1])]:
        d = a.decide(cont, disc)
        assert not d.valid and d.action is None and d.reason, (cont, disc)
    np.testing.assert_array_equal(a.default_action(), [0.0, 0.0])
    # a box that excludes zero: the default is zero clipped into it
    np.testing.assert_array_equal(ActionAdapter(spaces.Box(1.0, 3.0, (1,))).default_action(), [1.0])


def test_discrete_rules():
    a = ActionAdapter(spaces.Discrete(3, start=1))
    assert a.default_action() == 1
    assert a.decide([], [3]).action == 3
    for cont, disc in [([], [0]), ([], [4]), ([], []), ([], [1, 2]), ([0.0], [1])]:
        assert not a.decide(cont, disc).valid, (cont, disc)
    m = ActionAdapter(spaces.MultiDiscrete([2, 3]))
    np.testing.assert_array_equal(m.decide([], [1, 2]).action, [1, 2])
    assert not m.decide([], [2, 0]).valid


def test_unsupported_action_space_is_a_clear_error():
    # Dict/Tuple are supported (hybrid spaces, test_hybrid_actions.py); leaves must be
    # Box/Discrete/MultiDiscrete/MultiBinary
    for space in (spaces.Text(5), spaces.Dict({"a": spaces.Discrete(2), "b": spaces.Text(3)})):
        with pytest.raises(BridgeConfigError, match="not supported"):
            ActionAdapter(space)
