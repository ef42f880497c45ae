#!/usr/bin/env python3
"""Second-publisher drill against a running rz_agent (CartPole-sized: obs 4, Discrete(2)).

    "$RZ_PYTHON" publishers.py NAMESPACE OUT.json [GID_FILE]

A simulator-like publisher ("sim", frame_id "sim") sends three observations; then a second
publisher (an intruder, frame_id "intruder") appears mid-drill and its observations are
interleaved with the simulator's, five each. Every Action on NAMESPACE/action is matched to its
observation by stamp. OUT.json lists, per publisher, the source of every answer (None when
unanswered); the shell decides what the agent's publisher policy should have made of them.
With GID_FILE, the simulator's writer GUID is written there before waiting for the agent (so the
shell can start the agent with `publishers:=allow-list` naming it).
"""
from __future__ import annotations

import json
import sys

import rclpy

sys.path.insert(0, __import__("os").path.dirname(__file__))
from bad_input import Driver  # noqa: E402


def main() -> int:
    ns, out = sys.argv[1], sys.argv[2]
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    d = Driver(ctx, ns)
    d.connect("publishers_sim", limit_s=60.0, gid_file=sys.argv[3] if len(sys.argv) > 3 else None)
    ok = [0.01, 0.02, -0.01, 0.03]
    sent: dict[str, list] = {"sim": [], "intruder": []}

    def send(who: str, step: int, pub=None) -> None:
        key = d.send(0, step, ok, pub=pub, frame=who)
        a = d.answer(key)
        sent[who].append(None if a is None else int(a.source))

    for step in range(3):
        send("sim", step)
    node, pub = d.intruder()
    for i in range(5):
        send("intruder", 50 + i, pub=pub)
        send("sim", 3 + i)
    d.ex.remove_node(node)
    node.destroy_node()
    with open(out, "w") as f:
        json.dump(sent, f)
    print(json.dumps(sent))
    rclpy.shutdown(context=ctx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
