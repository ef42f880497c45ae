#!/usr/bin/env python3
"""Lockstep throughput of the bridge on CartPole-v1 with the rclpy TestAgent (not a test).

    "$RZ_PYTHON" sim_bridge/tests/bench_lockstep.py [episodes]

Prints the bridge's summary steps/s (first observation published -> last step) and the agent's
observation-to-next-observation round trip p50/p99. Run on an idle machine for real numbers."""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from harness import BridgeProcess, TestAgent, answer, cartpole_policy, unique_namespace  # noqa: E402


def main() -> int:
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    context = rclpy.context.Context()
    rclpy.init(context=context)
    ns = unique_namespace()
    arrivals: list[float] = []

    def policy(o):
        arrivals.append(time.perf_counter())
        return [answer(o, discrete=[cartpole_policy(o.data)])]

    bridge = BridgeProcess(ns, env_id="CartPole-v1", seed=3, max_episodes=episodes)
    agent = TestAgent(context, ns, policy)
    try:
        agent.spin_while(bridge, 600)
        rc, summary, _ = bridge.finish(10)
    finally:
        bridge.kill()
        agent.close()
        rclpy.shutdown(context=context)
    gaps = np.diff(arrivals) * 1e3
    print(f"exit {rc}: {summary['episodes']} episodes, {summary['steps']} steps, "
          f"{summary['steps_per_s']} steps/s (bridge), observation->observation round trip "
          f"p50 {np.percentile(gaps, 50):.3f} ms p99 {np.percentile(gaps, 99):.3f} ms")
    return rc


if __name__ == "__main__":
    sys.exit(main())
