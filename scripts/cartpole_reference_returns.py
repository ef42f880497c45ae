#!/usr/bin/env python3
"""Reference returns for reading CartPole worst-case results (issue 4), with gymnasium.

Writes results/robust/cartpole_reference_returns.json: the mean episode length over 200 seeded
episodes of (a) a constant action, (b) the "anti-policy" that always pushes the cart away from
the side the pole leans to (what an attacker achieves if it can make every observed angle look
mirrored), (c) a uniformly random policy. Run with the sim-bridge venv's python.
"""

import json
import pathlib
import statistics
import sys

import gymnasium as gym
import numpy as np

EPISODES = 200


def run(policy) -> dict:
    env = gym.make("CartPole-v1")
    rng = np.random.default_rng(0)
    lengths = []
    for seed in range(EPISODES):
        obs, _ = env.reset(seed=seed)
        n = 0
        while True:
            obs, _, term, trunc, _ = env.step(policy(obs, rng))
            n += 1
            if term or trunc:
                break
        lengths.append(n)
    return {"mean": statistics.fmean(lengths), "std": statistics.pstdev(lengths), "episodes": EPISODES}


def main() -> None:
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/robust")
    ref = {
        "constant_action": run(lambda o, r: 0),
        "anti_policy": run(lambda o, r: 0 if o[2] > 0 else 1),
        "random_policy": run(lambda o, r: int(r.integers(2))),
        "termination_angle_rad": 12 * 2 * np.pi / 360,
    }
    (out / "cartpole_reference_returns.json").write_text(json.dumps(ref, indent=2) + "\n")
    print(json.dumps(ref, indent=2))


if __name__ == "__main__":
    main()
