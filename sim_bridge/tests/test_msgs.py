"""rz_msgs in rclpy: the package imports, every message round-trips through CDR, the committed
byte fixtures are what rclpy produces, and they are what a subscriber receives over DDS."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
GEN = REPO / "rz_msgs" / "tests" / "gen_rclpy_fixtures.py"
CANONICAL = REPO / "rz_msgs" / "tests" / "fixtures" / "canonical.json"
FIXTURES = REPO / "rz_msgs" / "tests" / "fixtures" / "rclpy"
NAMES = ["Observation", "Action", "StepFeedback", "PerturbationInfo", "SearchInfo", "AgentDiagnostics"]


def _gen():
    spec = importlib.util.spec_from_file_location("gen_rclpy_fixtures", GEN)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def canonical_message(name: str):
    import rz_msgs.msg

    return _gen().fill(getattr(rz_msgs.msg, name)(), json.loads(CANONICAL.read_text())[name], name)


@pytest.mark.parametrize("name", NAMES)
def test_round_trip(name):
    from rclpy.serialization import deserialize_message, serialize_message
    import rz_msgs.msg

    msg = canonical_message(name)
    back = deserialize_message(serialize_message(msg), getattr(rz_msgs.msg, name))
    assert back == msg
    assert back != getattr(rz_msgs.msg, name)()   # the canonical values are not all defaults


def test_action_source_constants():
    from rz_msgs.msg import Action

    assert (Action.SOURCE_SEARCH, Action.SOURCE_HOLD_LAST, Action.SOURCE_ZERO,
            Action.SOURCE_POLICY_HEAD) == (0, 1, 2, 3)


def test_fixture_generator_rejects_incomplete_json(tmp_path):
    data = json.loads(CANONICAL.read_text())
    del data["Observation"]["step"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    proc = subprocess.run([sys.executable, str(GEN), "--json", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Observation: missing field(s) ['step']" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_committed_fixtures_are_what_rclpy_writes():
    proc = subprocess.run([sys.executable, str(GEN), "--check"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("ok ") == len(NAMES)


def test_fixtures_are_what_a_subscriber_receives(rclpy_context):
    """Publish each canonical message and take the raw bytes a subscription receives."""
    import rz_msgs.msg
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from harness import unique_namespace

    node = Node("rz_test_wire", namespace=unique_namespace(), context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        for name in NAMES:
            cls = getattr(rz_msgs.msg, name)
            got: list[bytes] = []
            pub = node.create_publisher(cls, f"wire_{name}", 10)
            node.create_subscription(cls, f"wire_{name}", got.append, 10, raw=True)
            deadline = time.monotonic() + 10
            while pub.get_subscription_count() < 1:
                assert time.monotonic() < deadline, f"{name}: no match within 10 s"
                executor.spin_once(timeout_sec=0.05)
            pub.publish(canonical_message(name))
            while not got:
                assert time.monotonic() < deadline, f"{name}: nothing received within 10 s"
                executor.spin_once(timeout_sec=0.05)
            assert got[0] == (FIXTURES / f"{name}.cdr").read_bytes(), name
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
