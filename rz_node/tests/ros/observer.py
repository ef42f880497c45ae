#!/usr/bin/env python3
"""rclpy observer for the ROS end-to-end suite (the interop proof on the receiving side).

    "$RZ_PYTHON" observer.py NAMESPACE OUT.json [LIMIT_S]

Subscribes to NAMESPACE/action (rz_msgs/Action from the Rust agent) and
NAMESPACE/perturbation_info (from the Rust attacker) until SIGTERM/SIGINT or LIMIT_S, then
writes counts, the largest linf - eps, and the actions' sources to OUT.json."""
from __future__ import annotations

import json
import signal
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions


def main() -> int:
    ns, out = sys.argv[1], sys.argv[2]
    limit = float(sys.argv[3]) if len(sys.argv) > 3 else 120.0
    from rz_msgs.msg import Action, PerturbationInfo

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("rz_e2e_observer", namespace=ns, context=ctx)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    rec = {"actions": 0, "sources": {}, "keys": [], "perturbations": 0, "max_excess": 0.0,
           "max_linf": 0.0, "linf_mismatch": 0, "modes": {}}

    def on_action(a):
        rec["actions"] += 1
        rec["sources"][str(a.source)] = rec["sources"].get(str(a.source), 0) + 1
        rec["keys"].append([a.episode, a.step, len(a.discrete), len(a.continuous)])

    def on_info(p):
        rec["perturbations"] += 1
        linf = max((abs(x - c) for x, c in zip(p.perturbed, p.clean)), default=0.0)
        rec["max_linf"] = max(rec["max_linf"], linf)
        rec["max_excess"] = max(rec["max_excess"], linf - p.eps)
        if abs(linf - p.linf) > 1e-12:
            rec["linf_mismatch"] += 1
        rec["modes"][p.mode] = rec["modes"].get(p.mode, 0) + 1

    node.create_subscription(Action, "action", on_action, qos)
    node.create_subscription(PerturbationInfo, "perturbation_info", on_info, qos)
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    end = time.monotonic() + limit
    while not stop["now"] and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    with open(out, "w") as f:
        json.dump(rec, f)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
