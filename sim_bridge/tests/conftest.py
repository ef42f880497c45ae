"""pytest set-up for the sim bridge tests: ROS isolation and hard time limits.

- ROS_DOMAIN_ID: one per test run (RZ_TEST_DOMAIN_ID, else derived from the pid), so parallel
  runs on one machine do not see each other; every bridge also runs in its own namespace.
- ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a private XDG_RUNTIME_DIR.
- Every test runs in its own temporary working directory.
- Every test has a hard limit (faulthandler dumps the stacks and exits the process), on top of
  the deadlines inside each wait.
"""
from __future__ import annotations

import faulthandler
import os
import tempfile
from typing import Iterator

import pytest

os.environ["ROS_DOMAIN_ID"] = os.environ.get("RZ_TEST_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("XDG_RUNTIME_DIR", tempfile.mkdtemp(prefix="rz-xdg-"))
HARD_LIMIT_S = float(os.environ.get("RZ_TEST_HARD_LIMIT_S", "120"))


@pytest.fixture(autouse=True)
def private_cwd(tmp_path, monkeypatch) -> None:
    """Run each test (and the bridges it starts) in its own folder: MuJoCo writes
    MUJOCO_LOG.TXT into the working directory."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(autouse=True)
def hard_time_limit() -> Iterator[None]:
    """Kill the whole run (with stack dumps) if one test exceeds HARD_LIMIT_S."""
    faulthandler.dump_traceback_later(HARD_LIMIT_S, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


@pytest.fixture(scope="session")
def rclpy_context() -> Iterator[object]:
    """One rclpy context for the in-process test nodes of the whole run."""
    import rclpy

    context = rclpy.context.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)
