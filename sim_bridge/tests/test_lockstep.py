"""The bridge in lockstep against direct gymnasium rollouts: same seed + same actions => the
same observations, rewards and returns; stale and bad actions are counted and handled."""
from __future__ import annotations

import math

import numpy as np

from harness import answer, assert_same_floats, cartpole_policy, reference_rollout, run


def test_cartpole_lockstep_matches_gymnasium(rclpy_context):
    seed, episodes = 3, 3
    rc, summary, stderr, log = run(
        rclpy_context, lambda o: [answer(o, discrete=[cartpole_policy(o.data)])],
        env_id="CartPole-v1", mode="lockstep", seed=seed, max_episodes=episodes)
    assert rc == 0, stderr
    ref = reference_rollout("CartPole-v1", seed, lambda _i, obs: cartpole_policy(obs), episodes=episodes)
    assert summary["status"] == "ok"
    assert summary["episodes"] == episodes
    assert summary["returns"] == ref.returns
    assert summary["lengths"] == ref.lengths
    assert summary["steps"] == sum(ref.lengths)
    assert summary["stale_actions"] == summary["invalid_actions"] == 0
    assert summary["republished_observations"] == 0
    # every observation the agent saw is the one gymnasium produced, in order
    assert len(log.observations) == len(ref.observations)
    for got, want in zip(log.observations, ref.observations):
        assert_same_floats(list(got.data), want)
    assert [f.reward for f in log.feedback] == ref.rewards
    # episode / step counters: episode increments at reset, step restarts at 0
    assert [(o.episode, o.step) for o in log.observations] == [
        (e, s) for e, n in enumerate(ref.lengths) for s in range(n)]
    assert log.feedback[-1].terminated or log.feedback[-1].truncated
    assert log.feedback[-1].episode_return == ref.returns[-1]
    assert all(o.header.frame_id == "CartPole-v1" for o in log.observations)
    print(f"lockstep CartPole: {summary['steps']} steps at {summary['steps_per_s']} steps/s")


def test_stale_and_duplicate_actions_are_counted_and_ignored(rclpy_context):
    seed, episodes = 5, 2

    def policy(o):
        good = answer(o, discrete=[cartpole_policy(o.data)])
        wrong_stamp = answer(o, discrete=[1 - cartpole_policy(o.data)])
        wrong_stamp.observation_stamp.nanosec = (o.header.stamp.nanosec + 1) % 1_000_000_000
        wrong_step = answer(o, discrete=[1 - cartpole_policy(o.data)])
        wrong_step.step = o.step + 1
        # stale ones first, then the right one, then a duplicate of it (stale once stepped)
        return [wrong_stamp, wrong_step, good, good]

    rc, summary, stderr, log = run(rclpy_context, policy, env_id="CartPole-v1", seed=seed,
                                   max_episodes=episodes)
    assert rc == 0, stderr
    ref = reference_rollout("CartPole-v1", seed, lambda _i, obs: cartpole_policy(obs), episodes=episodes)
    assert summary["returns"] == ref.returns
    steps = summary["steps"]
    # 2 stale before + 1 duplicate after each step; the duplicate of the very last step arrives
    # after the bridge has stopped (actions are not counted once it is done)
    assert summary["stale_actions"] == 3 * steps - 1, summary
    assert summary["invalid_actions"] == 0
    assert "ignoring stale action" in stderr


def test_invalid_cartpole_actions_hold_the_last_valid_one(rclpy_context):
    seed, episodes = 7, 2
    bad = [dict(discrete=[2]), dict(discrete=[-1]), dict(discrete=[0, 1]),
           dict(continuous=[0.5], discrete=[1]), dict()]   # range, range, length, extra part, empty

    def policy(o):
        if o.step % 3 == 2:
            return [answer(o, **bad[(o.step // 3) % len(bad)])]
        return [answer(o, discrete=[cartpole_policy(o.data)])]

    held = {"a": 0}

    def choose(step, obs):   # the documented rule: an invalid action repeats the last valid one
        if step % 3 != 2:
            held["a"] = cartpole_policy(obs)
        return held["a"]

    rc, summary, stderr, log = run(rclpy_context, policy, env_id="CartPole-v1", seed=seed,
                                   max_episodes=episodes)
    assert rc == 0, stderr
    ref = reference_rollout("CartPole-v1", seed, choose, episodes=episodes)
    assert summary["returns"] == ref.returns
    assert summary["lengths"] == ref.lengths
    assert summary["invalid_actions"] == sum(sum(1 for s in range(n) if s % 3 == 2) for n in ref.lengths)
    assert summary["invalid_actions"] > 0
    assert summary["stale_actions"] == 0
    assert "holding the last valid action" in stderr


def test_pendulum_continuous_clip_and_nan(rclpy_context):
    seed, steps = 11, 40

    def value(step: int) -> float:
        return [0.5, 5.0, float("nan"), -3.0, 1.5][step % 5]   # in box, clipped, NaN, clipped

    def policy(o):
        return [answer(o, continuous=[value(o.step)])]

    held = {"a": 0.0}

    def choose(step, _obs):
        v = value(step)
        if not math.isnan(v):
            held["a"] = max(-2.0, min(2.0, v))
        return np.array([held["a"]], dtype=np.float32)

    rc, summary, stderr, log = run(rclpy_context, policy, env_id="Pendulum-v1", seed=seed,
                                   max_steps=steps)
    assert rc == 0, stderr
    ref = reference_rollout("Pendulum-v1", seed, choose, steps=steps)
    assert summary["steps"] == steps and summary["episodes"] == 0
    assert [f.reward for f in log.feedback] == ref.rewards
    assert summary["partial_episode_return"] == sum(ref.rewards)
    assert summary["clipped_actions"] == sum(1 for i in range(steps) if abs(value(i)) > 2)
    assert summary["invalid_actions"] == sum(1 for i in range(steps) if math.isnan(value(i)))
    for got, want in zip(log.observations, ref.observations):
        assert_same_floats(list(got.data), want)


def test_env_kwargs_and_topic_remapping(rclpy_context):
    # env_kwargs is YAML-parsed by rcl first: a JSON object must be quoted as a YAML string
    rc, summary, stderr, log = run(
        rclpy_context, lambda o: [answer(o, discrete=[o.step % 2])],
        remaps={"observation": "sim/obs_clean", "action": "agent/cmd", "step_feedback": "sim/fb"},
        env_id="CartPole-v1", seed=0, max_episodes=3, env_kwargs="'{\"max_episode_steps\": 5}'")
    assert rc == 0, stderr
    assert summary["lengths"] == [5, 5, 5]
    assert len(log.observations) == 15 and len(log.feedback) == 15
    assert [f.truncated for f in log.feedback].count(True) == 3
