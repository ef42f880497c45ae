"""Hybrid (Dict / Tuple) action spaces in the bridge: the Action message's two vectors map onto
the Box and discrete leaves in the space's order; the IEEE volt-var ids are hosted like any
other gymnasium id, in lockstep, matching a direct rollout exactly."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from harness import answer, assert_same_floats, reference_rollout, run
from rz_sim_bridge.envs import ActionAdapter, BridgeConfigError, make_env

IEEE34 = "rz_voltvar:rz/IEEE34-v0"


def test_dict_space_maps_both_vectors():
    a = ActionAdapter(spaces.Dict({"continuous": spaces.Box(-1, 1, (3,), np.float32),
                                   "discrete": spaces.MultiDiscrete([2, 3])}))
    assert (a.continuous_dim, a.discrete_dim) == (3, 2)
    d = a.decide([0.5, -1.0, 1.0], [1, 2])
    assert d.valid and not d.clipped
    np.testing.assert_array_equal(d.action["continuous"], [0.5, -1.0, 1.0])
    assert d.action["continuous"].dtype == np.float32
    np.testing.assert_array_equal(d.action["discrete"], [1, 2])
    c = a.decide([5.0, 0.0, 0.0], [0, 0])
    assert c.valid and c.clipped and c.action["continuous"][0] == 1.0
    for cont, disc in [([0.0] * 3, [2, 0]), ([0.0] * 3, [0, 3]), ([0.0] * 3, [-1, 0]),
                       ([0.0] * 2, [0, 0]), ([0.0] * 3, [0]), ([float("nan")] * 3, [0, 0]),
                       ([], [])]:
        assert not a.decide(cont, disc).valid, (cont, disc)
    default = a.default_action()
    np.testing.assert_array_equal(default["continuous"], [0, 0, 0])
    np.testing.assert_array_equal(default["discrete"], [0, 0])
    assert a.space.contains(default)


def test_tuple_and_nested_spaces_keep_their_order():
    space = spaces.Tuple((spaces.Discrete(3, start=1), spaces.Box(0.0, 2.0, (2, 1)),
                          spaces.Dict({"b": spaces.Box(-1, 1, (1,)), "a": spaces.MultiBinary(2)})))
    a = ActionAdapter(space)
    assert (a.continuous_dim, a.discrete_dim) == (3, 3)
    d = a.decide([0.5, 1.5, -0.5], [3, 1, 0])
    assert d.valid
    first, box, inner = d.action
    assert first == 3 and isinstance(first, int)
    np.testing.assert_array_equal(box, [[0.5], [1.5]])
    np.testing.assert_array_equal(inner["b"], [-0.5])
    np.testing.assert_array_equal(inner["a"], [1, 0])
    assert space.contains(d.action)
    assert not a.decide([0.5, 1.5, -0.5], [0, 1, 0]).valid       # Discrete starts at 1
    assert a.default_action()[0] == 1 and space.contains(a.default_action())
    # gymnasium sorts Dict keys: "a" (box) comes before "b" (box)
    s = ActionAdapter(spaces.Dict({"b": spaces.Box(-1, 1, (1,)), "a": spaces.Box(-2, 2, (1,))}))
    act = s.decide([1.5, 0.5], []).action
    assert act["a"][0] == 1.5 and act["b"][0] == 0.5


def test_ieee34_is_hosted_with_a_hybrid_space():
    env = make_env(IEEE34)
    a = ActionAdapter(env.action_space)
    assert (a.continuous_dim, a.discrete_dim) == (8, 2)
    env.reset(seed=0)
    env.step(a.default_action())
    d = a.decide([1.0] * 6 + [0.0, 0.0], [1, 0])
    assert d.valid
    env.step(d.action)
    env.close()
    assert ActionAdapter(make_env("rz_voltvar:rz/IEEE34Box-v0").action_space).continuous_dim == 10
    with pytest.raises(BridgeConfigError, match="hybrid action space"):
        make_env(IEEE34, action_type="continuous")


def _levels_at(step: int) -> tuple[list[float], list[int]]:
    """A deterministic hybrid answer: taps sweep, batteries discharge then charge, caps toggle."""
    taps = [((step * 3 + i) % 33) / 16 - 1 for i in range(6)]
    bats = [0.5 if step < 12 else -0.5, 0.25]
    return taps + bats, [step % 2, 1]


def test_ieee34_lockstep_matches_a_direct_rollout(rclpy_context):
    def policy(o):
        cont, disc = _levels_at(o.step)
        return [answer(o, continuous=cont, discrete=disc)]

    rc, summary, stderr, log = run(rclpy_context, policy, env_id=IEEE34, seed=2, max_episodes=1,
                                   env_kwargs="'{\"profile\": 7}'")
    assert rc == 0, stderr
    ref = reference_rollout(IEEE34, 2, lambda i, _obs: {
        "continuous": np.asarray(_levels_at(i)[0], np.float32),
        "discrete": np.asarray(_levels_at(i)[1])}, episodes=1, env_kwargs={"profile": 7})
    assert summary["status"] == "ok" and summary["lengths"] == [24]
    assert summary["returns"] == ref.returns
    assert summary["invalid_actions"] == summary["clipped_actions"] == 0
    assert len(log.observations) == 24 and all(len(o.data) == 107 for o in log.observations)
    for got, want in zip(log.observations, ref.observations):
        assert_same_floats(list(got.data), want)
    assert [f.reward for f in log.feedback] == ref.rewards
    assert log.feedback[-1].terminated and not log.feedback[-1].truncated


def test_ieee34_box_id_with_bad_answers(rclpy_context):
    # the flat Box id (what an agent emitting one box, e.g. rz_agent untrained:107:10, sends);
    # a wrong length and a NaN are invalid (held), an out-of-box value is clipped and counted
    def policy(o):
        if o.step == 3:
            return [answer(o, continuous=[0.0] * 9)]
        if o.step == 4:
            return [answer(o, continuous=[float("nan")] * 10)]
        return [answer(o, continuous=[1.5 if o.step == 5 else 0.2] + [0.0] * 9)]

    rc, summary, stderr, _ = run(rclpy_context, policy, env_id="rz_voltvar:rz/IEEE34Box-v0",
                                 seed=0, max_episodes=1)
    assert rc == 0, stderr
    assert summary["lengths"] == [24] and summary["steps"] == 24
    assert summary["invalid_actions"] == 2 and summary["clipped_actions"] == 1
