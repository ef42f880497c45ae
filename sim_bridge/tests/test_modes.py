"""Watchdog, real-time mode, start-up failures, signals, and one MuJoCo and one highway-env run."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from harness import (BridgeProcess, answer, assert_same_floats, cartpole_policy,
                     reference_rollout, run, unique_namespace)


def test_watchdog_republishes_once_then_exits_nonzero(rclpy_context):
    t0 = time.monotonic()
    rc, summary, stderr, log = run(rclpy_context, policy=None, env_id="CartPole-v1",
                                   action_timeout_s=0.5, deadline_s=30)
    assert rc == 3, stderr
    assert summary["status"] == "action_timeout"
    assert summary["republished_observations"] == 1 and summary["steps"] == 0
    assert len(log.observations) == 2
    first, again = log.observations
    assert (first.header.stamp, first.episode, first.step) == (again.header.stamp, 0, 0)
    assert "republishing the observation once" in stderr and "giving up" in stderr
    assert time.monotonic() - t0 < 20


def test_late_answer_to_a_republished_observation_is_accepted(rclpy_context):
    seen = {"n": 0}

    def policy(o):   # ignore the first copy of each observation: answer only the republished one
        seen["n"] += 1
        return [] if seen["n"] % 2 else [answer(o, discrete=[cartpole_policy(o.data)])]

    rc, summary, stderr, _ = run(rclpy_context, policy, env_id="CartPole-v1", action_timeout_s=0.2,
                                 max_steps=3, deadline_s=30)
    assert rc == 0, stderr
    assert summary["steps"] == 3 and summary["republished_observations"] == 3


def test_realtime_holds_the_latest_action(rclpy_context):
    rate = 100.0
    rc, summary, stderr, log = run(
        rclpy_context, lambda o: [answer(o, discrete=[0])],   # short episodes (about 10 steps)
        env_id="CartPole-v1", mode="realtime", rate_hz=rate, seed=1, max_steps=200, deadline_s=60)
    assert rc == 0, stderr
    assert summary["status"] == "ok" and summary["steps"] == 200
    # paced by the timer: not faster than the rate, and not far slower on an idle machine
    assert 200 / rate * 0.9 <= 200 / summary["steps_per_s"] <= 200 / rate * 4, summary
    assert summary["held_steps"] < 200
    assert summary["episodes"] >= 5 and len(summary["returns"]) == summary["episodes"]
    assert summary["stale_actions"] + summary["invalid_actions"] < 200
    assert len(log.feedback) == 200


def test_no_agent_is_an_error_not_a_hang():
    bridge = BridgeProcess(unique_namespace(), env_id="CartPole-v1", wait_for_agent_s=1.0)
    rc, summary, stderr = bridge.finish(30)
    assert rc == 4 and summary["status"] == "no_agent"
    assert "no agent after 1.0 s" in stderr


def test_config_errors_exit_2_with_a_message():
    for params, text in [({"env_id": "No-Such-Env-v0"}, "No-Such-Env-v0"),
                         ({"mode": "fast"}, "mode must be one of"),
                         ({"env_kwargs": "{not yaml"}, "invalid --ros-args"),
                         ({"env_kwargs": "'{not json'"}, "env_kwargs is not valid JSON"),
                         ({"env_kwargs": "'[1, 2]'"}, "env_kwargs must be a JSON object"),
                         ({"seed": "abc"}, "parameter seed: expected int"),
                         ({"env_id": "CartPole-v1", "action_type": "continuous"}, "discrete action space"),
                         ({"rate_hz": -1.0}, "rate_hz must be > 0")]:
        rc, summary, stderr = BridgeProcess(unique_namespace(), **params).finish(30)
        assert rc == 2 and summary["status"] == "config_error", (params, stderr)
        assert text in summary["error"] and text in stderr, (params, summary)


def test_sigint_stops_cleanly_with_a_summary():
    bridge = BridgeProcess(unique_namespace(), env_id="CartPole-v1", wait_for_agent_s=60.0)
    deadline = time.monotonic() + 30
    while "waiting up to" not in bridge.stderr():
        assert time.monotonic() < deadline and bridge.running(), bridge.stderr()
        time.sleep(0.1)
    bridge.proc.send_signal(signal.SIGINT)
    rc, summary, _ = bridge.finish(15)
    assert rc == 0 and summary["status"] == "interrupted"


def test_hopper_steps(rclpy_context):
    actions = [[0.1, -0.2, 0.3], [1.0, 0.0, -1.0], [0.0, 0.5, 0.5]]
    rc, summary, stderr, log = run(
        rclpy_context, lambda o: [answer(o, continuous=actions[o.step % 3])], images=True,
        env_id="Hopper-v5", seed=2, max_steps=3, publish_images=True, image_rate_hz=100.0)
    assert rc == 0, stderr
    ref = reference_rollout("Hopper-v5", 2, lambda s, _o: np.array(actions[s % 3], np.float32), steps=3)
    assert summary["steps"] == 3 and summary["clipped_actions"] == 0
    assert [len(o.data) for o in log.observations] == [11, 11, 11]
    for got, want in zip(log.observations, ref.observations):
        assert_same_floats(list(got.data), want)
    assert [f.reward for f in log.feedback] == ref.rewards
    assert log.images, "no image received"   # MuJoCo renders headless with MUJOCO_GL=egl
    img = log.images[0]
    assert (img.height, img.width, img.encoding) == (480, 480, "rgb8")
    assert np.frombuffer(bytes(img.data), np.uint8).std() > 0


def test_highway_fast_flat_observation_and_images(rclpy_context):
    rc, summary, stderr, log = run(
        rclpy_context, lambda o: [answer(o, discrete=[1])], images=True,
        env_id="highway-fast-v0", seed=4, max_steps=3, publish_images=True, image_rate_hz=100.0)
    assert rc == 0, stderr
    # highway-env keeps process-global state (an env built with ContinuousAction earlier in this
    # pytest process changes later highway-fast-v0 dynamics), so the reference runs in a fresh
    # process, like the bridge does
    code = ("import json, harness; r = harness.reference_rollout('highway-fast-v0', 4, "
            "lambda _s, _o: 1, steps=3); print(json.dumps(r.observations))")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60, check=True).stdout
    ref_observations = json.loads(out.strip().splitlines()[-1])
    assert [len(o.data) for o in log.observations] == [25, 25, 25]   # Kinematics 5 vehicles x 5
    for got, want in zip(log.observations, ref_observations):
        assert_same_floats(list(got.data), want)
    assert log.images, "no image received"
    img = log.images[0]
    assert img.encoding == "rgb8" and img.step == img.width * 3
    assert len(img.data) == img.height * img.width * 3 and (img.height, img.width) == (150, 600)
    assert np.frombuffer(bytes(img.data), np.uint8).std() > 0   # not a blank frame


def test_env_failures_are_reported_not_crashes(rclpy_context, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).parent))
    rc, summary, stderr, _ = run(rclpy_context, lambda o: [answer(o, discrete=[0])],
                                 env_id="rz_test/Faulty-v0", env_modules="faulty_envs")
    assert rc == 5 and summary["status"] == "env_error", stderr
    assert summary["steps"] == 2 and "boom at step 3" in summary["error"]
    # a renderer that fails stops the images, not the simulation
    rc, summary, stderr, log = run(
        rclpy_context, lambda o: [answer(o, discrete=[0])], images=True, env_id="rz_test/Faulty-v0",
        env_modules="faulty_envs", publish_images=True,
        env_kwargs="'{\"explode_at\": 100, \"bad_render\": true}'", max_steps=5)
    assert rc == 0, stderr
    assert summary["steps"] == 5 and summary["images_published"] == 0 and not log.images
    assert "no renderer" in summary["image_error"] and "rendering failed" in stderr
