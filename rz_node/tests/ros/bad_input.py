#!/usr/bin/env python3
"""Bad-input drill against a running rz_agent (CartPole-sized: obs 4, Discrete(2)).

    "$RZ_PYTHON" bad_input.py NAMESPACE OUT.json

An rclpy publisher sends, on NAMESPACE/observation: a valid observation, NaN, Inf, a wrong
length, an out-of-order step, a stale stamp, an absurd (finite) value, then a second
publisher (an intruder) sends one observation with a huge episode number, after which the
first one's observations must still be searched (the lock-out bug); the first publisher
restarts its counters at episode 0 step 0 (a restarted simulator behind one writer) and must be
followed at once; a burst of 10,000; then it vanishes (its node is destroyed) and a new
publisher comes back after a pause. Every answer on NAMESPACE/action is
matched to its observation by stamp. Writes per-case results to OUT.json and exits non-zero
when a case got no answer or a search answer where a fallback was due."""
from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

SEARCH = 0


class Driver:
    def __init__(self, ctx, ns: str) -> None:
        from rz_msgs.msg import Action, Observation
        self.Observation = Observation
        self.ctx, self.ns = ctx, ns
        self.answers: dict[tuple[int, int], object] = {}
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.sub_node = rclpy.create_node("bad_input_listener", namespace=ns, context=ctx)
        self.sub_node.create_subscription(Action, "action", self._on_action, self.qos)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.sub_node)
        self.pub_node = None
        self.pub = None

    def _on_action(self, a) -> None:
        self.answers[(a.observation_stamp.sec, a.observation_stamp.nanosec)] = a

    def connect(self, name: str, limit_s: float = 30.0, gid_file: str | None = None) -> None:
        self.pub_node = rclpy.create_node(name, namespace=self.ns, context=self.ctx)
        self.pub = self.pub_node.create_publisher(self.Observation, "observation", self.qos)
        self.ex.add_node(self.pub_node)
        if gid_file:
            self.write_gid(name, gid_file)
        end = time.monotonic() + limit_s
        while self.pub.get_subscription_count() < 1 or self.sub_node.count_publishers(self.ns + "/action") < 1:
            if time.monotonic() > end:
                raise SystemExit("agent not discovered")
            self.ex.spin_once(timeout_sec=0.05)
        self.spin(0.5)

    def write_gid(self, name: str, path: str) -> None:
        """Writes the DDS writer GUID (hex, 16 bytes) of node `name`'s observation publisher, as
        the agent logs and matches it (for publishers:=allow-list)."""
        for info in self.pub_node.get_publishers_info_by_topic(self.ns + "/observation"):
            if info.node_name == name:
                gid = bytes(info.endpoint_gid)[:16].hex()
                with open(path + ".tmp", "w") as f:
                    f.write(gid)
                __import__("os").replace(path + ".tmp", path)
                return
        raise SystemExit(f"no publisher of {name} in the graph")

    def intruder(self, limit_s: float = 30.0):
        """A second publisher on the same topic, matched before it returns."""
        node = rclpy.create_node("bad_input_intruder", namespace=self.ns, context=self.ctx)
        pub = node.create_publisher(self.Observation, "observation", self.qos)
        self.ex.add_node(node)
        end = time.monotonic() + limit_s
        while pub.get_subscription_count() < 1:
            if time.monotonic() > end:
                raise SystemExit("intruder not matched")
            self.ex.spin_once(timeout_sec=0.05)
        self.spin(0.5)
        return node, pub

    def vanish(self) -> None:
        self.ex.remove_node(self.pub_node)
        self.pub_node.destroy_node()
        self.pub_node = self.pub = None

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def send(self, episode: int, step: int, data, age_s: float = 0.0, pub=None, frame: str = "bad_input"):
        m = self.Observation()
        t = time.time_ns() - int(age_s * 1e9)
        m.header.stamp.sec, m.header.stamp.nanosec = t // 1_000_000_000, t % 1_000_000_000
        m.header.frame_id = frame
        m.episode, m.step, m.data = episode, step, [float(x) for x in data]
        (pub or self.pub).publish(m)
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    def answer(self, key, limit_s: float = 3.0):
        end = time.monotonic() + limit_s
        while key not in self.answers and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
        return self.answers.get(key)


def main() -> int:
    ns, out = sys.argv[1], sys.argv[2]
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    d = Driver(ctx, ns)
    d.connect("bad_input_sim")
    ok = [0.01, 0.02, -0.01, 0.03]
    cases = [
        ("valid", (0, 5, ok, 0.0), True),
        ("nan", (0, 6, [float("nan"), 0, 0, 0], 0.0), False),
        ("inf", (0, 7, [0, float("inf"), 0, 0], 0.0), False),
        ("wrong_length", (0, 8, [0.0, 0.0, 0.0], 0.0), False),
        ("out_of_order", (0, 2, ok, 0.0), False),
        ("stale", (0, 9, ok, 10.0), False),
        ("valid_again", (0, 10, ok, 0.0), True),
        ("absurd", (0, 11, [1e30, 0, 0, 0], 0.0), False),
    ]
    results, failed = {}, []
    for name, (ep, step, data, age), want_search in cases:
        a = d.answer(d.send(ep, step, data, age))
        r = {"answered": a is not None, "source": None if a is None else int(a.source)}
        if a is not None:
            r["discrete"] = list(a.discrete)
        results[name] = r
        if a is None or (a.source == SEARCH) != want_search or (a is not None and len(a.discrete) != 1):
            failed.append(name)
    # An intruder's single observation with a huge episode number must not lock the first
    # publisher out (it used to make every later observation "out of order", for good).
    node, pub = d.intruder()
    a = d.answer(d.send(10**12, 0, ok, pub=pub))
    results["intruder"] = {"answered": a is not None}
    if a is None:
        failed.append("intruder")
    for name, (ep, step) in (("after_intruder", (0, 12)), ("after_intruder_2", (0, 13)),
                             ("restart", (0, 0)), ("restart_next", (0, 1))):
        a = d.answer(d.send(ep, step, ok))
        results[name] = {"answered": a is not None, "source": None if a is None else int(a.source)}
        if a is None or a.source != SEARCH:
            failed.append(name)
    d.ex.remove_node(node)
    node.destroy_node()
    # Burst: 10,000 observations as fast as rclpy publishes them (valid, increasing steps, ep 1).
    t0 = time.monotonic()
    keys = [d.send(1, i, ok) for i in range(10_000)]
    pub_s = time.monotonic() - t0
    d.spin(3.0)
    got = sum(1 for k in keys if k in d.answers)
    results["burst"] = {"sent": len(keys), "answered": got, "publish_s": round(pub_s, 3)}
    if got < 1 or keys[-1] not in d.answers:
        failed.append("burst")
    # The simulator vanishes mid-episode, then a new one appears.
    d.vanish()
    d.spin(4.0)
    d.connect("bad_input_sim2")
    a = d.answer(d.send(2, 0, ok))
    results["after_vanish"] = {"answered": a is not None, "source": None if a is None else int(a.source)}
    if a is None or a.source != SEARCH:
        failed.append("after_vanish")
    results["failed"] = failed
    with open(out, "w") as f:
        json.dump(results, f, indent=1)
    print(json.dumps(results))
    rclpy.shutdown(context=ctx)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
