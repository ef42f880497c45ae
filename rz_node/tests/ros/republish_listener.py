#!/usr/bin/env python3
"""rclpy receiver for the republish suite (tests/ci.d/45-republish.sh): proves
`rz_republish` publishes under the ROS type names rclpy (Fast DDS) matches, with every
field intact.

    "$RZ_PYTHON" republish_listener.py EXPECTED.jsonl OUT.json LIMIT_S [FROM=TO ...]

EXPECTED.jsonl is `rz_bags cat BAG` (one {"topic", "type", "log_time_ns", "message"} per
line). Subscribes to every topic (renamed by FROM=TO, like the republisher's -r remappings) with
its type, collects until each topic has its count or LIMIT_S passes, then compares the
messages per topic in order, field by field: exact for integers, strings and float64;
float32 fields (latency_ms, root_value, visit_policy...) after rounding both sides to
float32. Writes counts and mismatches to OUT.json; exit 0 only when everything matched."""
from __future__ import annotations

import array
import importlib
import json
import struct
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def to_plain(msg):
    """A ROS message as nested dicts/lists, with the float32 fields marked."""
    out = {}
    for name, typ in msg.get_fields_and_field_types().items():
        v = getattr(msg, name)
        if hasattr(v, "get_fields_and_field_types"):
            out[name] = to_plain(v)
        elif isinstance(v, (array.array, list, tuple)) or hasattr(v, "tolist"):
            vals = v.tolist() if hasattr(v, "tolist") else list(v)
            out[name] = [f32(x) for x in vals] if typ == "sequence<float>" else vals
        elif typ == "float":
            out[name] = f32(v)
        else:
            out[name] = v
    return out


def f32_fields(msg_cls) -> set[str]:
    return {n for n, t in msg_cls.get_fields_and_field_types().items() if t in ("float", "sequence<float>")}


def normalise(expected: dict, f32s: set[str]) -> dict:
    e = dict(expected)
    for n in f32s:
        if isinstance(e.get(n), list):
            e[n] = [f32(x) for x in e[n]]
        elif isinstance(e.get(n), (int, float)):
            e[n] = f32(e[n])
    return e


def main() -> int:
    expected_path, out_path, limit = sys.argv[1], sys.argv[2], float(sys.argv[3])
    renames = dict(a.split("=", 1) for a in sys.argv[4:])
    expected: dict[str, list] = {}
    types: dict[str, type] = {}
    for line in open(expected_path):
        rec = json.loads(line)
        topic = renames.get(rec["topic"], rec["topic"])
        pkg, _, name = rec["type"].split("/")
        types[topic] = getattr(importlib.import_module(f"{pkg}.msg"), name)
        expected.setdefault(topic, []).append(rec["message"])

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("rz_republish_listener", context=ctx)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    got: dict[str, list] = {t: [] for t in expected}
    for topic, cls in types.items():
        node.create_subscription(cls, topic, lambda m, t=topic: got[t].append(to_plain(m)), qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    end = time.monotonic() + limit
    while time.monotonic() < end and any(len(got[t]) < len(expected[t]) for t in expected):
        ex.spin_once(timeout_sec=0.05)

    mismatches, first = 0, None
    for topic, want in expected.items():
        f32s = f32_fields(types[topic])
        for i, (g, w) in enumerate(zip(got[topic], want)):
            if g != normalise(w, f32s):
                mismatches += 1
                first = first or {"topic": topic, "index": i, "got": g, "want": w}
    report = {
        "expected": {t: len(v) for t, v in expected.items()},
        "received": {t: len(v) for t, v in got.items()},
        "mismatches": mismatches,
        "first_mismatch": first,
    }
    with open(out_path, "w") as f:
        json.dump(report, f)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    complete = all(len(got[t]) == len(expected[t]) for t in expected)
    print(json.dumps({k: report[k] for k in ("expected", "received", "mismatches")}))
    return 0 if complete and mismatches == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
