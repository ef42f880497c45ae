#!/usr/bin/env python3
"""Writes the golden trajectories that prove rz_core's CartPole-v1 and Pendulum-v1 match gymnasium.

For each environment: a few episodes with gymnasium.make(id) (TimeLimit included), seeded resets,
and a fixed, seeded action sequence. Each episode records gymnasium's initial physical state
(env.unwrapped.state, float64) and, per step, the action, the observation (float32), the reward
(float64), terminated and truncated. The Rust test replays the same initial state and actions.

Usage: python scripts/gen_golden_trajectories.py OUT_DIR   (needs gymnasium==1.4.0, numpy)
"""

import json
import sys

import gymnasium as gym
import numpy as np


def run(env_id: str, episodes: int, seed: int, action_fn) -> dict:
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    out = {"env_id": env_id, "gymnasium": gym.__version__, "numpy": np.__version__, "episodes": []}
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        ep_rec = {"initial_state": [float(v) for v in env.unwrapped.state], "steps": []}
        while True:
            action = action_fn(rng)
            obs, reward, terminated, truncated, _ = env.step(action)
            ep_rec["steps"].append(
                {
                    "action": action.tolist() if isinstance(action, np.ndarray) else int(action),
                    "obs": [float(v) for v in obs],
                    "reward": float(reward),
                    "terminated": bool(terminated),
                    "truncated": bool(truncated),
                }
            )
            if terminated or truncated:
                break
        out["episodes"].append(ep_rec)
    return out


def main() -> None:
    out_dir = sys.argv[1]
    # CartPole: random pushes end episodes early; a biased controller (push toward the pole's
    # lean, with noise) reaches the 500-step truncation in the last episode.
    cart = run("CartPole-v1", 4, 100, lambda rng: int(rng.integers(0, 2)))
    env = gym.make("CartPole-v1")
    env.reset(seed=7)
    rec = {"initial_state": [float(v) for v in env.unwrapped.state], "steps": []}
    rng = np.random.default_rng(7)
    while True:
        th, thdot = env.unwrapped.state[2], env.unwrapped.state[3]
        a = int(th + 0.5 * thdot > 0) if rng.random() > 0.05 else int(rng.integers(0, 2))
        obs, reward, terminated, truncated, _ = env.step(a)
        rec["steps"].append({"action": a, "obs": [float(v) for v in obs], "reward": float(reward),
                             "terminated": bool(terminated), "truncated": bool(truncated)})
        if terminated or truncated:
            break
    cart["episodes"].append(rec)
    with open(f"{out_dir}/cartpole_golden.json", "w") as f:
        json.dump(cart, f)
    pend = run("Pendulum-v1", 3, 200,
               lambda rng: rng.uniform(-2.5, 2.5, size=(1,)).astype(np.float32))
    with open(f"{out_dir}/pendulum_golden.json", "w") as f:
        json.dump(pend, f)
    for name, d in (("cartpole", cart), ("pendulum", pend)):
        print(name, [len(e["steps"]) for e in d["episodes"]])


if __name__ == "__main__":
    main()
