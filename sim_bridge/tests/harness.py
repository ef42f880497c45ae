"""Test harness: a bridge subprocess, an in-process rclpy test agent, and direct gymnasium
reference rollouts to compare against. Every wait has a deadline."""
from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

_NS_COUNTER = itertools.count()


def unique_namespace() -> str:
    """A ROS namespace of its own for one bridge + agent pair."""
    return f"/rz_test_{os.getpid()}_{next(_NS_COUNTER)}"


class BridgeProcess:
    """`python -m rz_sim_bridge` in a subprocess, in namespace `ns`, with ROS parameters."""

    def __init__(self, ns: str, remaps: dict[str, str] | None = None, **params: Any) -> None:
        args = [sys.executable, "-m", "rz_sim_bridge", "--ros-args", "-r", f"__ns:={ns}"]
        for src, dst in (remaps or {}).items():
            args += ["-r", f"{src}:={dst}"]
        for name, value in params.items():
            if isinstance(value, bool):
                value = "true" if value else "false"
            args += ["-p", f"{name}:={value}"]
        self.args = args
        self.stderr_file = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=self.stderr_file, text=True)
        self.t0 = time.monotonic()

    def running(self) -> bool:
        return self.proc.poll() is None

    def finish(self, timeout_s: float) -> tuple[int, dict[str, Any], str]:
        """Wait for exit (kill after timeout_s); return (exit code, summary, stderr)."""
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
            raise AssertionError(f"bridge did not exit within {timeout_s} s: {self.stderr()[-3000:]}")
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        assert lines, f"no summary line on stdout {out!r}; stderr: {self.stderr()[-3000:]}"
        summary = json.loads(lines[-1])
        assert summary.get("rz_sim_bridge") == "summary", summary
        return self.proc.returncode, summary, self.stderr()

    def stderr(self) -> str:
        self.stderr_file.seek(0)
        return self.stderr_file.read()

    def kill(self) -> None:
        if self.running():
            self.proc.kill()
            self.proc.wait(timeout=10)


Policy = Callable[[Any], list[Any]]  # Observation msg -> list of Action msgs to publish


@dataclass
class AgentLog:
    observations: list[Any] = field(default_factory=list)
    feedback: list[Any] = field(default_factory=list)
    images: list[Any] = field(default_factory=list)


class TestAgent:
    """An rclpy node answering each Observation with the messages `policy` returns."""

    __test__ = False  # not a pytest class

    def __init__(self, context: Any, ns: str, policy: Policy | None, images: bool = False,
                 topics: dict[str, str] | None = None) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rz_msgs.msg import Action, Observation, StepFeedback

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.node = Node(f"rz_test_agent_{next(_NS_COUNTER)}", namespace=ns, context=context)
        self.log = AgentLog()
        self.policy = policy
        self.unanswered: list[Any] = []
        self.matched = False
        t = {"action": "action", "observation": "observation", "step_feedback": "step_feedback",
             **(topics or {})}
        self.pub = self.node.create_publisher(Action, t["action"], qos)
        self.node.create_subscription(Observation, t["observation"], self._on_obs, qos)
        self.node.create_subscription(StepFeedback, t["step_feedback"], self.log.feedback.append, qos)
        if images:
            from sensor_msgs.msg import Image
            self.node.create_subscription(Image, "image", self.log.images.append, qos)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_obs(self, msg: Any) -> None:
        self.log.observations.append(msg)
        if self.policy is not None:
            self.unanswered.append(msg)
            self._answer()

    def _answer(self) -> None:
        # Answer only once our action publisher has matched the bridge's subscription: with
        # volatile QoS an earlier answer could be lost (the bridge would then wait for its watchdog).
        if not self.unanswered:
            return
        if not self.matched:
            self.matched = self.pub.get_subscription_count() >= 1
            if not self.matched:
                return
        for obs in self.unanswered:
            for action in self.policy(obs):
                self.pub.publish(action)
        self.unanswered.clear()

    def spin_while(self, bridge: BridgeProcess, deadline_s: float) -> None:
        """Serve the bridge until it exits (or fail after deadline_s)."""
        end = time.monotonic() + deadline_s
        while bridge.running():
            if time.monotonic() > end:
                bridge.kill()
                raise AssertionError(f"bridge still running after {deadline_s} s: {bridge.stderr()[-3000:]}")
            self.executor.spin_once(timeout_sec=0.02)
            self._answer()
        # drain what is still in flight
        drain_end = time.monotonic() + 0.3
        while time.monotonic() < drain_end:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def run(context: Any, policy: Policy | None, deadline_s: float = 60.0, images: bool = False,
        remaps: dict[str, str] | None = None, **params):
    """Run one bridge against a TestAgent answering with `policy`; returns (rc, summary, stderr, log)."""
    ns = unique_namespace()
    bridge = BridgeProcess(ns, remaps=remaps, **params)
    agent = TestAgent(context, ns, policy, images=images, topics=remaps)
    try:
        agent.spin_while(bridge, deadline_s)
        rc, summary, stderr = bridge.finish(10)
    finally:
        bridge.kill()
        agent.close()
    return rc, summary, stderr, agent.log


def answer(obs: Any, continuous: list[float] = (), discrete: list[int] = ()) -> Any:
    """An Action answering `obs` exactly (stamp, episode, step)."""
    from builtin_interfaces.msg import Time
    from rz_msgs.msg import Action

    a = Action()   # copies: rclpy message fields hold references
    a.header.stamp = Time(sec=obs.header.stamp.sec, nanosec=obs.header.stamp.nanosec)
    a.observation_stamp = Time(sec=obs.header.stamp.sec, nanosec=obs.header.stamp.nanosec)
    a.episode, a.step = obs.episode, obs.step
    a.continuous = [float(v) for v in continuous]
    a.discrete = [int(v) for v in discrete]
    return a


def cartpole_policy(obs: list[float]) -> int:
    """A fixed, deterministic, mediocre CartPole policy (episodes of a few dozen steps)."""
    return int(obs[2] + 0.1 * obs[3] > 0)


@dataclass
class Reference:
    returns: list[float]
    lengths: list[int]
    observations: list[list[float]]   # every observation the agent would see, in order
    rewards: list[float]


def reference_rollout(env_id: str, seed: int, choose: Callable[[int, list[float]], Any],
                      episodes: int = 0, steps: int = 0, **make_kwargs: Any) -> Reference:
    """Run gymnasium directly, the way the bridge does: reset(seed) once, then reset().

    `choose(step_in_episode, flat_obs)` returns the env action for each step."""
    import gymnasium as gym
    from rz_sim_bridge.envs import flatten_observation, make_env

    env: gym.Env = make_env(env_id, **make_kwargs)
    obs, _ = env.reset(seed=seed)
    ref = Reference([], [], [], [])
    ret, length, total = 0.0, 0, 0
    while True:
        flat = flatten_observation(env.observation_space, obs)
        ref.observations.append(flat)
        obs, reward, term, trunc, _ = env.step(choose(length, flat))
        total += 1
        ret += float(reward)
        length += 1
        ref.rewards.append(float(reward))
        if term or trunc:
            ref.returns.append(ret)
            ref.lengths.append(length)
            ret, length = 0.0, 0
            if episodes and len(ref.returns) >= episodes:
                break
            obs, _ = env.reset()
        if steps and total >= steps:
            ref.observations.append(flatten_observation(env.observation_space, obs))
            break
    env.close()
    return ref


def assert_same_floats(a: list[float], b: list[float]) -> None:
    np.testing.assert_array_equal(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
