"""Vector-environment worker for the Rust learner: N copies of any registered gymnasium env in
one gymnasium vector env (``AsyncVectorEnv`` with shared memory, or ``SyncVectorEnv``), stepped
in whole batches over stdin/stdout with a compact binary framing (no per-step JSON).

    python -m rz_sim_bridge.vecworker --env-id Hopper-v5 --num-envs 8 [--sync]
        [--env-kwargs JSON] [--env-modules rz_voltvar,...]

Handshake: one JSON line on stdout, ``{"rz_vecworker": 1, ...}`` with the flattened spaces, or
``{"rz_vecworker": 1, "error": "..."}`` (then exit 2) when the env cannot be built or one of its
spaces is unsupported (images, unbounded actions, text, graphs, sequences).

Frames, little endian. Request: ``u8 op, u32 n, n bytes``; reply: ``u8 status (0 ok, 1 error),
u32 n, n bytes`` (an error's payload is its UTF-8 message). With N envs, D observation floats,
C continuous and K discrete action dimensions:
- op 1 RESET, payload ``u64 seed``: sub-env i is reset with seed + i. Reply ``f32[N*D]``.
- op 2 STEP, payload ``f32[N*C]`` (env units, clipped to the box here) then ``u32[N*K]``
  (0-based per dimension; the env's own start offsets are added here). Reply ``f32[N*D] obs,
  f64[N] reward, u8[N] terminated, u8[N] truncated, u8[N] done, f32[N*D] final_obs``. Autoreset
  is gymnasium's SAME_STEP mode: where ``done``, ``obs`` is already the next episode's first
  observation and ``final_obs`` the last observation of the finished one (zeros elsewhere).
- op 3 CLOSE: closes the envs, reply empty, exit 0.
- op 4 BENCH, payload ``u32 steps``: steps the vector env ``steps`` times with its own random
  actions, timed here (gymnasium's own rate, no framing). Reply ``f64 seconds``.
End of stdin (the learner died or was killed) closes the envs and exits.
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import time
from typing import Any, BinaryIO

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from .envs import ActionAdapter, BridgeConfigError, import_modules, is_highway_env

PROTOCOL = 1
RESET, STEP, CLOSE, BENCH = 1, 2, 3, 4


def check_observation_space(space: spaces.Space) -> None:
    """Refuse what a flat float vector cannot carry faithfully."""
    if isinstance(space, spaces.Box):
        if space.dtype == np.uint8 and len(space.shape) >= 2:
            raise BridgeConfigError(f"image observations are not supported: {space}")
        return
    if isinstance(space, (spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)):
        return
    if isinstance(space, spaces.Dict):
        for sub in space.spaces.values():
            check_observation_space(sub)
        return
    if isinstance(space, spaces.Tuple):
        for sub in space.spaces:
            check_observation_space(sub)
        return
    raise BridgeConfigError(f"observation space {space} is not supported (Box, Discrete, "
                            "MultiDiscrete, MultiBinary and Dict/Tuple of them are)")


def make_one(env_id: str, kwargs: dict[str, Any]):
    """A constructor for one flattened sub-env (Dict/Tuple observations flattened the gymnasium way)."""
    def thunk():
        env = gym.make(env_id, **kwargs)
        if not isinstance(env.observation_space, spaces.Box) or len(env.observation_space.shape) != 1:
            env = gym.wrappers.FlattenObservation(env)
        return env
    return thunk


def describe(env_id: str, kwargs: dict[str, Any]) -> tuple[dict, ActionAdapter]:
    """Build one env to read and check its spaces; the handshake fields and the action adapter."""
    try:
        probe = gym.make(env_id, **kwargs)
    except Exception as err:  # noqa: BLE001 - any failure to build the env is a start-up error
        raise BridgeConfigError(f"gym.make({env_id!r}, {kwargs}) failed: {type(err).__name__}: {err}") from err
    try:
        check_observation_space(probe.observation_space)
        adapter = ActionAdapter(probe.action_space)
        if not (np.all(np.isfinite(adapter.low)) and np.all(np.isfinite(adapter.high))):
            raise BridgeConfigError(f"unbounded continuous actions are not supported: {probe.action_space}")
        flat = spaces.flatten_space(probe.observation_space)
        steps = probe.spec.max_episode_steps if probe.spec is not None else None
        return {
            "rz_vecworker": PROTOCOL, "env_id": env_id, "obs_dim": int(spaces.flatdim(probe.observation_space)),
            "obs_low": np.asarray(flat.low, np.float64).ravel().tolist(),
            "obs_high": np.asarray(flat.high, np.float64).ravel().tolist(),
            "continuous_low": adapter.low.tolist(), "continuous_high": adapter.high.tolist(),
            "discrete_n": (adapter.d_high - adapter.d_low + 1).tolist(),
            "max_episode_steps": steps,
            "observation_space": str(probe.observation_space), "action_space": str(probe.action_space),
        }, adapter
    finally:
        probe.close()


def finite_json(obj: Any) -> Any:
    """JSON has no ±inf: unbounded observation limits are sent as null."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, list):
        return [finite_json(x) for x in obj]
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    return obj


def read_exact(f: BinaryIO, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = f.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def reply(out: BinaryIO, status: int, payload: bytes) -> None:
    out.write(struct.pack("<BI", status, len(payload)) + payload)  # one write, one syscall
    out.flush()


class Worker:
    """The vector env and the action mapping of one worker process."""

    def __init__(self, envs, adapter: ActionAdapter, n: int, obs_dim: int) -> None:
        self.envs, self.adapter, self.n, self.d = envs, adapter, n, obs_dim
        self.c, self.k = adapter.continuous_dim, adapter.discrete_dim

    def reset(self, payload: bytes) -> bytes:
        (seed,) = struct.unpack("<Q", payload)
        obs, _ = self.envs.reset(seed=int(seed) % (2**63))
        return np.asarray(obs, np.float32).reshape(self.n * self.d).tobytes()

    def actions(self, payload: bytes):
        want = 4 * self.n * (self.c + self.k)
        if len(payload) != want:
            raise ValueError(f"STEP payload {len(payload)} bytes, expected {want}")
        cont = np.frombuffer(payload, np.float32, self.n * self.c).reshape(self.n, self.c).astype(np.float64)
        disc = np.frombuffer(payload, np.uint32, self.n * self.k, 4 * self.n * self.c).reshape(self.n, self.k)
        if not np.all(np.isfinite(cont)):
            raise ValueError("NaN/Inf in continuous actions")
        disc = disc.astype(np.int64) + self.adapter.d_low
        if np.any(disc > self.adapter.d_high):
            raise ValueError(f"discrete action out of range: {disc.tolist()}")
        cont = np.clip(cont, self.adapter.low, self.adapter.high)
        space = self.envs.single_action_space
        # Fast paths for the plain spaces; hybrid (Dict/Tuple) ones are assembled per env.
        if isinstance(space, spaces.Box):
            return cont.reshape((self.n, *space.shape)).astype(space.dtype)
        if isinstance(space, spaces.Discrete):
            return disc[:, 0].astype(space.dtype)
        if isinstance(space, (spaces.MultiDiscrete, spaces.MultiBinary)):
            return disc.reshape((self.n, *space.shape)).astype(space.dtype)
        one = [self.adapter._assemble(cont[i], disc[i]) for i in range(self.n)]
        return gym.vector.utils.concatenate(space, one, gym.vector.utils.create_empty_array(space, self.n))

    def step(self, payload: bytes) -> bytes:
        obs, rew, term, trunc, info = self.envs.step(self.actions(payload))
        done = np.logical_or(term, trunc)
        final = np.zeros((self.n, self.d), np.float32)
        mask = info.get("_final_obs", np.zeros(self.n, bool))
        for i in np.flatnonzero(mask):
            final[i] = np.asarray(info["final_obs"][i], np.float32).reshape(self.d)
        return b"".join([np.asarray(obs, np.float32).reshape(self.n * self.d).tobytes(),
                         np.asarray(rew, np.float64).tobytes(),
                         np.asarray(term, np.uint8).tobytes(), np.asarray(trunc, np.uint8).tobytes(),
                         done.astype(np.uint8).tobytes(), final.tobytes()])

    def bench(self, payload: bytes) -> bytes:
        (steps,) = struct.unpack("<I", payload)
        self.envs.action_space.seed(0)
        acts = [self.envs.action_space.sample() for _ in range(min(steps, 64))]
        t = time.perf_counter()
        for s in range(steps):
            self.envs.step(acts[s % len(acts)])
        return struct.pack("<d", time.perf_counter() - t)


def serve(worker: Worker, inp: BinaryIO, out: BinaryIO) -> int:
    ops = {RESET: worker.reset, STEP: worker.step, BENCH: worker.bench}
    while True:
        head = read_exact(inp, 5)
        if head is None:
            return 0
        op, n = struct.unpack("<BI", head)
        payload = read_exact(inp, n) if n else b""
        if payload is None:
            return 0
        if op == CLOSE:
            reply(out, 0, b"")
            return 0
        try:
            fn = ops.get(op)
            if fn is None:
                raise ValueError(f"unknown op {op}")
            reply(out, 0, fn(payload))
        except Exception as err:  # noqa: BLE001 - reported to the learner, which decides
            reply(out, 1, f"{type(err).__name__}: {err}".encode())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rz_sim_bridge.vecworker")
    ap.add_argument("--env-id", required=True)
    ap.add_argument("--num-envs", type=int, default=1)
    ap.add_argument("--env-kwargs", default="{}")
    ap.add_argument("--env-modules", default="")
    ap.add_argument("--sync", action="store_true", help="SyncVectorEnv (one process) instead of AsyncVectorEnv")
    a = ap.parse_args(argv)
    out = sys.stdout.buffer
    try:
        kwargs = json.loads(a.env_kwargs)
        if not isinstance(kwargs, dict):
            raise BridgeConfigError(f"--env-kwargs must be a JSON object, not {a.env_kwargs!r}")
        import_modules([m for m in a.env_modules.split(",") if m])
        if is_highway_env(a.env_id):
            import_modules(["highway_env"])
        if a.num_envs < 1:
            raise BridgeConfigError(f"--num-envs must be >= 1, not {a.num_envs}")
        hello, adapter = describe(a.env_id, kwargs)
    except (BridgeConfigError, json.JSONDecodeError) as err:
        out.write((json.dumps({"rz_vecworker": PROTOCOL, "error": str(err)}) + "\n").encode())
        out.flush()
        return 2
    fns = [make_one(a.env_id, kwargs) for _ in range(a.num_envs)]
    mode = {"autoreset_mode": AutoresetMode.SAME_STEP}
    envs = (gym.vector.SyncVectorEnv(fns, **mode) if a.sync
            else gym.vector.AsyncVectorEnv(fns, shared_memory=True, **mode))
    hello.update(num_envs=a.num_envs, vectorization="sync" if a.sync else "async")
    out.write((json.dumps(finite_json(hello)) + "\n").encode())
    out.flush()
    try:
        return serve(Worker(envs, adapter, a.num_envs, hello["obs_dim"]), sys.stdin.buffer, out)
    finally:
        envs.close()


if __name__ == "__main__":
    sys.exit(main())
