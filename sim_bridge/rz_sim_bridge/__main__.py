"""Entry point: `python -m rz_sim_bridge --ros-args -p env_id:=Pendulum-v1 -p mode:=lockstep ...`.

Runs the SimBridge node until it is done (max_episodes / max_steps reached, watchdog, no agent,
env failure) or SIGINT/SIGTERM, then prints one JSON summary line on stdout (ROS logs go to
stderr) and exits with the status's code (rz_sim_bridge.node.EXIT_CODES).
"""
from __future__ import annotations

import json
import signal
import sys
from dataclasses import fields
from typing import Any

USAGE = """usage: python -m rz_sim_bridge [--ros-args -p NAME:=VALUE ... -r FROM:=TO ...]

Parameters (default):
{params}
Topics: observation (rz_msgs/Observation, out), step_feedback (rz_msgs/StepFeedback, out),
action (rz_msgs/Action, in), image (sensor_msgs/Image, out, only with publish_images:=true).
See sim_bridge/README.md."""


def _usage() -> str:
    from .params import BridgeParams

    rows = [f"  {f.name:24s} {f.default!r}" for f in fields(BridgeParams)]
    return USAGE.format(params="\n".join(rows))


def _print_summary(summary: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(summary) + "\n")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    """Run the bridge; returns the process exit code."""
    argv = list(sys.argv if argv is None else argv)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    try:
        extra = remove_ros_args(argv)[1:]
    except Exception as err:  # noqa: BLE001 - rclpy's RCLInvalidROSArgsError, e.g. bad YAML in -p
        msg = f"invalid --ros-args: {err}"
        print(f"rz_sim_bridge: configuration error: {msg}", file=sys.stderr)
        _print_summary({"rz_sim_bridge": "summary", "status": "config_error", "error": msg})
        return 2
    if extra:
        print(_usage(), file=sys.stderr if extra != ["--help"] and extra != ["-h"] else sys.stdout)
        return 0 if extra in (["--help"], ["-h"]) else 2

    from .envs import BridgeConfigError
    from .node import EXIT_CODES, SimBridge

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = {"signal": None}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    try:
        try:
            node = SimBridge()
        except BridgeConfigError as err:
            print(f"rz_sim_bridge: configuration error: {err}", file=sys.stderr)
            _print_summary({"rz_sim_bridge": "summary", "status": "config_error", "error": str(err)})
            return EXIT_CODES["config_error"]
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while node.status is None and stop["signal"] is None:
            executor.spin_once(timeout_sec=0.1)
        if node.status is None:
            node.get_logger().info(f"signal {stop['signal']}: stopping")
            node._finish("interrupted")
        summary = node.summary()
        if not node.flush(0.5):
            # Fast DDS readers acknowledge on the writer's heartbeat (period up to 3 s), so this
            # is common and usually harmless: the data has normally been delivered already.
            node.get_logger().debug("not every message acknowledged within 0.5 s")
        _print_summary(summary)
        return EXIT_CODES[summary["status"]]
    finally:
        if node is not None:
            node.env.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
