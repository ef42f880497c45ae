"""The bridge node: one gymnasium environment behind `observation`, `step_feedback`, `action`
(and optionally `image`) topics, in lockstep or real-time mode.

Lockstep: after publishing an Observation the sim waits for the Action that answers it (same
observation_stamp, episode and step); other actions are counted as stale and ignored. A watchdog
republishes the observation once after `action_timeout_s` and stops the node (status
"action_timeout") after a second timeout. Real-time: a timer steps the sim at `rate_hz` with the
latest valid action held. Both reset at episode end and stop after `max_episodes` / `max_steps`.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rz_msgs.msg import Action, Observation, StepFeedback
from sensor_msgs.msg import Image

from .envs import (ActionAdapter, BridgeConfigError, Decision, flatten_observation, import_modules,
                   make_env)
from .params import BridgeParams, declare_and_read

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
# step_feedback is for recording: a deep history so a slow reader does not lose steps
FEEDBACK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE)
LOG_THROTTLE_S = 2.0

# Exit codes of `python -m rz_sim_bridge` for each final status.
EXIT_CODES = {"ok": 0, "interrupted": 0, "config_error": 2, "action_timeout": 3, "no_agent": 4,
              "env_error": 5}


class SimBridge(Node):
    """rclpy node wrapping one gymnasium environment (see module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("rz_sim_bridge", **node_kwargs)
        self.p: BridgeParams = declare_and_read(self)
        import_modules(self.p.module_list())
        self.env = make_env(self.p.env_id, self.p.action_type, self.p.publish_images,
                            self.p.env_kwargs_dict())
        self.adapter = ActionAdapter(self.env.action_space)
        self.held_action = self.adapter.default_action()

        self.obs_pub = self.create_publisher(Observation, "observation", QOS)
        self.fb_pub = self.create_publisher(StepFeedback, "step_feedback", FEEDBACK_QOS)
        self.img_pub = self.create_publisher(Image, "image", QOS) if self.p.publish_images else None
        self.act_sub = self.create_subscription(Action, "action", self._on_action, QOS)

        self.status: str | None = None     # set when the node is done (see EXIT_CODES)
        self.env_error: str | None = None
        self.counters = {"stale_actions": 0, "invalid_actions": 0, "clipped_actions": 0,
                         "republished_observations": 0, "held_steps": 0,
                         "late_ticks": 0}
        self.returns: list[float] = []
        self.lengths: list[int] = []
        self.total_steps = 0
        self.episode = 0
        self.step_in_episode = 0
        self.episode_return = 0.0
        self.pending: Observation | None = None   # last published observation
        self.pending_since = 0.0
        self.republished = False
        self.new_action = False
        self.last_tick = 0.0
        self.last_image = -np.inf
        self.images_published = 0
        self.image_error: str | None = None
        self.t_start = time.monotonic()
        self.t_running = 0.0

        try:
            obs, _ = self.env.reset(seed=self.p.seed)
        except Exception as err:  # noqa: BLE001 - reported as a start-up error
            raise BridgeConfigError(f"{self.p.env_id}: reset(seed={self.p.seed}) failed: "
                                    f"{type(err).__name__}: {err}") from err
        self.current_obs = obs
        self.waiting_until = time.monotonic() + self.p.wait_for_agent_s
        self._wait_timer = self.create_timer(0.05, self._wait_for_agent)
        self._tick_timer = None
        self.get_logger().info(
            f"{self.p.env_id} ({self.p.mode}, seed {self.p.seed}): observation length "
            f"{len(flatten_observation(self.env.observation_space, obs))}, action space "
            f"{self.env.action_space}; waiting up to {self.p.wait_for_agent_s} s for the agent")

    # ----- start-up ---------------------------------------------------------------------------
    def _agent_present(self) -> bool:
        if self.obs_pub.get_subscription_count() < 1:
            return False
        return self.p.mode == "realtime" or self.act_sub.get_publisher_count() >= 1

    def _wait_for_agent(self) -> None:
        if self.status is not None:
            return
        if self._agent_present():
            self._wait_timer.cancel()
            self.t_running = time.monotonic()
            self.get_logger().info("agent discovered; starting")
            self._publish_observation()
            if self.p.mode == "lockstep":
                period = min(0.1, self.p.action_timeout_s / 10)
                self._tick_timer = self.create_timer(period, self._watchdog)
            else:
                self._tick_timer = self.create_timer(1.0 / self.p.rate_hz, self._realtime_tick)
        elif time.monotonic() > self.waiting_until:
            what = "a subscriber on observation" + (
                "" if self.p.mode == "realtime" else " and a publisher on action")
            self.get_logger().error(f"no agent after {self.p.wait_for_agent_s} s (needs {what})")
            self._finish("no_agent")

    # ----- publishing -------------------------------------------------------------------------
    def _publish_observation(self) -> None:
        msg = Observation()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.p.env_id
        msg.episode = self.episode
        msg.step = self.step_in_episode
        msg.data = flatten_observation(self.env.observation_space, self.current_obs)
        self.pending, self.pending_since, self.republished = msg, time.monotonic(), False
        self.obs_pub.publish(msg)
        self._maybe_publish_image(msg)

    def _maybe_publish_image(self, obs_msg: Observation) -> None:
        if self.img_pub is None or time.monotonic() - self.last_image < 1.0 / self.p.image_rate_hz:
            return
        try:
            frame = np.ascontiguousarray(self.env.render(), dtype=np.uint8)
            if frame.ndim != 3 or frame.shape[2] != 3:
                raise ValueError(f"render() returned shape {frame.shape}, not (H, W, 3)")
        except Exception as err:  # noqa: BLE001 - images are optional: stop them, keep the sim
            self.image_error = f"{type(err).__name__}: {err}"
            self.get_logger().error(f"rendering failed ({self.image_error}): no more images")
            self.img_pub = None
            return
        img = Image()
        img.header = obs_msg.header
        img.height, img.width = int(frame.shape[0]), int(frame.shape[1])
        img.encoding, img.is_bigendian, img.step = "rgb8", 0, int(frame.shape[1]) * 3
        img.data = frame.tobytes()
        self.img_pub.publish(img)
        self.images_published += 1
        self.last_image = time.monotonic()

    # ----- stepping ---------------------------------------------------------------------------
    def _apply(self, decision: Decision | None) -> None:
        """Step the env once with `decision` (None: hold the last valid action)."""
        if decision is not None and decision.valid:
            self.held_action = decision.action
        try:
            obs, reward, terminated, truncated, _ = self.env.step(self.held_action)
        except Exception as err:  # noqa: BLE001 - a simulator failure ends the run, reported
            self._env_failed("step", err)
            return
        self.total_steps += 1
        self.episode_return += float(reward)
        fb = StepFeedback()
        fb.header.stamp = self.get_clock().now().to_msg()
        fb.header.frame_id = self.p.env_id
        fb.episode, fb.step = self.episode, self.step_in_episode
        fb.reward, fb.terminated, fb.truncated = float(reward), bool(terminated), bool(truncated)
        fb.episode_return = self.episode_return
        self.fb_pub.publish(fb)
        self.step_in_episode += 1
        self.current_obs = obs
        if terminated or truncated:
            self.returns.append(self.episode_return)
            self.lengths.append(self.step_in_episode)
            self.get_logger().info(f"episode {self.episode} ended after {self.step_in_episode} steps, "
                                   f"return {self.episode_return:.3f}")
            self.episode += 1
            self.step_in_episode, self.episode_return = 0, 0.0
            if self.p.max_episodes and len(self.returns) >= self.p.max_episodes:
                self._finish("ok")
                return
            try:
                self.current_obs, _ = self.env.reset()
            except Exception as err:  # noqa: BLE001
                self._env_failed("reset", err)
                return
        if self.p.max_steps and self.total_steps >= self.p.max_steps:
            self._finish("ok")
            return
        self._publish_observation()

    def _env_failed(self, what: str, err: Exception) -> None:
        self.env_error = f"env.{what} failed: {type(err).__name__}: {err}"
        self.get_logger().error(self.env_error)
        self._finish("env_error")

    def _decide(self, msg: Action) -> Decision:
        decision = self.adapter.decide(msg.continuous, msg.discrete)
        if not decision.valid:
            self.counters["invalid_actions"] += 1
            self.get_logger().warning(f"invalid action for episode {msg.episode} step {msg.step} "
                                      f"({decision.reason}): holding the last valid action "
                                      f"[{self.counters['invalid_actions']} so far]",
                                      throttle_duration_sec=LOG_THROTTLE_S)
        elif decision.clipped:
            self.counters["clipped_actions"] += 1
            self.get_logger().warning(f"action {list(msg.continuous)} {decision.reason}: clipped "
                                      f"[{self.counters['clipped_actions']} so far]",
                                      throttle_duration_sec=LOG_THROTTLE_S)
        return decision

    def _stale(self, msg: Action, why: str) -> None:
        self.counters["stale_actions"] += 1
        self.get_logger().warning(f"ignoring stale action (episode {msg.episode}, step {msg.step}): "
                                  f"{why} [{self.counters['stale_actions']} so far]",
                                  throttle_duration_sec=LOG_THROTTLE_S)

    def _on_action(self, msg: Action) -> None:
        if self.status is not None:
            return
        if self.pending is None:
            self._stale(msg, "no observation published yet")
            return
        if self.p.mode == "realtime":
            if msg.episode != self.episode:
                self._stale(msg, f"current episode is {self.episode}")
                return
            decision = self._decide(msg)
            if decision.valid:
                self.held_action, self.new_action = decision.action, True
            return
        want = self.pending
        if (msg.observation_stamp != want.header.stamp or msg.episode != want.episode
                or msg.step != want.step):
            self._stale(msg, f"waiting for the answer to episode {want.episode} step {want.step}")
            return
        self._apply(self._decide(msg))

    def _realtime_tick(self) -> None:
        if self.status is not None:
            return
        now = time.monotonic()
        if self.last_tick and now - self.last_tick > 1.5 / self.p.rate_hz:
            self.counters["late_ticks"] += 1
            self.get_logger().warning(f"step started {now - self.last_tick:.4f} s after the previous "
                                      f"one (period {1.0 / self.p.rate_hz:.4f} s) "
                                      f"[{self.counters['late_ticks']} so far]",
                                      throttle_duration_sec=LOG_THROTTLE_S)
        self.last_tick = now
        if not self.new_action:
            self.counters["held_steps"] += 1
        self.new_action = False
        self._apply(None)

    def _watchdog(self) -> None:
        if self.status is not None or self.pending is None:
            return
        waited = time.monotonic() - self.pending_since
        if waited < self.p.action_timeout_s:
            return
        if not self.republished:
            self.counters["republished_observations"] += 1
            self.get_logger().warning(f"no action for episode {self.pending.episode} step "
                                      f"{self.pending.step} after {self.p.action_timeout_s} s: "
                                      "republishing the observation once")
            self.obs_pub.publish(self.pending)
            self.pending_since, self.republished = time.monotonic(), True
        else:
            self.get_logger().error(f"still no action after a second {self.p.action_timeout_s} s: "
                                    "giving up")
            self._finish("action_timeout")

    # ----- end --------------------------------------------------------------------------------
    def _finish(self, status: str) -> None:
        if self.status is None:
            self.status = status
            self.t_end = time.monotonic()

    def flush(self, timeout_s: float = 0.5) -> bool:
        """Wait until subscribers acknowledged what was published (messages still in flight
        when the process exits are lost); False if that took longer than timeout_s."""
        from rclpy.duration import Duration

        ok = True
        for pub in (self.fb_pub, self.obs_pub):
            ok = pub.wait_for_all_acked(Duration(seconds=timeout_s)) and ok
        return ok

    def summary(self) -> dict[str, Any]:
        """The JSON summary printed on stdout at exit (see README for the fields)."""
        t_end = getattr(self, "t_end", time.monotonic())
        running = max(t_end - self.t_running, 1e-9) if self.t_running else 0.0
        return {
            "rz_sim_bridge": "summary",
            "status": self.status or "interrupted",
            "env_id": self.p.env_id, "mode": self.p.mode, "seed": self.p.seed,
            "episodes": len(self.returns), "returns": self.returns, "lengths": self.lengths,
            "steps": self.total_steps,
            "partial_episode_steps": self.step_in_episode,
            "partial_episode_return": self.episode_return,
            **self.counters,
            "images_published": self.images_published,
            **({"image_error": self.image_error} if self.image_error else {}),
            **({"error": self.env_error} if self.env_error else {}),
            "wall_s": round(t_end - self.t_start, 3),
            "steps_per_s": round(self.total_steps / running, 1) if running else 0.0,
        }
