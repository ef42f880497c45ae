#!/usr/bin/env python3
"""Reference returns for reading the Pendulum-v1 target of issue 2 (>= -200), with gymnasium.

Writes OUT/pendulum_reference_returns.json (OUT defaults to results/core): the mean return over
EPISODES gymnasium-seeded episodes (reset(seed=0..EPISODES-1), 200 steps each) of
(a) zero torque, (b) uniformly random torque, (c) a near-optimal planner: value iteration on a
(theta, theta_dot) grid of the exact Pendulum-v1 dynamics and cost (bilinear interpolation,
discount GAMMA), acting by one-step lookahead on the converged values. (c) says how far from
the best achievable a learned agent is; its per-episode returns cluster by how many swings the
start state needs, as the agents' do. Run with the sim-bridge venv's python (numpy, gymnasium).
"""

import json
import pathlib
import statistics
import sys

import numpy as np

EPISODES = 200
G, M, L, DT, MAX_SPEED, MAX_TORQUE = 10.0, 1.0, 1.0, 0.05, 8.0, 2.0
GAMMA = 0.99
N_TH, N_THD = 201, 161
ACTIONS = np.linspace(-MAX_TORQUE, MAX_TORQUE, 41)


def wrap(th):
    return ((th + np.pi) % (2 * np.pi)) - np.pi


def step(th, thd, u):
    """Pendulum-v1's transition and cost (gymnasium/envs/classic_control/pendulum.py)."""
    cost = wrap(th) ** 2 + 0.1 * thd**2 + 0.001 * u**2
    thd2 = np.clip(thd + (3 * G / (2 * L) * np.sin(th) + 3.0 / (M * L**2) * u) * DT, -MAX_SPEED, MAX_SPEED)
    return th + thd2 * DT, thd2, cost


class Grid:
    """Value function on a periodic-in-theta grid, bilinear interpolation."""

    def __init__(self):
        self.th = np.linspace(-np.pi, np.pi, N_TH, endpoint=False)
        self.thd = np.linspace(-MAX_SPEED, MAX_SPEED, N_THD)
        self.v = np.zeros((N_TH, N_THD))

    def weights(self, th, thd):
        """Corner indices and bilinear weights of the states (th, thd) on the grid."""
        x = (wrap(th) + np.pi) / (2 * np.pi) * N_TH
        i0 = np.floor(x).astype(int) % N_TH
        fx = x - np.floor(x)
        i1 = (i0 + 1) % N_TH
        y = (np.clip(thd, -MAX_SPEED, MAX_SPEED) + MAX_SPEED) / (2 * MAX_SPEED) * (N_THD - 1)
        j0 = np.clip(np.floor(y).astype(int), 0, N_THD - 2)
        fy = y - j0
        idx = [(i0, j0), (i1, j0), (i0, j0 + 1), (i1, j0 + 1)]
        w = [(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]
        return idx, w

    def interpolate(self, idx, w):
        """V at the states whose corners and weights `weights` returned."""
        return sum(wk * self.v[i, j] for (i, j), wk in zip(idx, w))

    def value(self, th, thd):
        return self.interpolate(*self.weights(th, thd))

    def q(self, th, thd):
        """Q over ACTIONS, shape th.shape + (len(ACTIONS),): -cost + GAMMA * V(next)."""
        th2, thd2, cost = step(th[..., None], thd[..., None], ACTIONS)
        return -cost + GAMMA * self.value(th2, thd2)

    def act(self, th: float, thd: float) -> float:
        """The planner's torque at (th, thd): one-step lookahead on the values."""
        return float(ACTIONS[np.argmax(self.q(np.array(th), np.array(thd)))])

    def solve(self, tol=1e-4, max_iters=5000):
        """Value iteration; the transitions are fixed, so their interpolation is computed once."""
        th, thd = np.meshgrid(self.th, self.thd, indexing="ij")
        th2, thd2, cost = step(th[..., None], thd[..., None], ACTIONS)
        idx, w = self.weights(th2, thd2)
        for it in range(max_iters):
            new = (-cost + GAMMA * self.interpolate(idx, w)).max(axis=-1)
            delta = np.abs(new - self.v).max()
            self.v = new
            if delta < tol:
                return it + 1
        return max_iters


def planner_episode(grid: Grid, th: float, thd: float, steps: int = 200) -> tuple:
    """The planner's return over `steps` steps from (th, thd) on the dynamics above, and its torques."""
    total, torques = 0.0, []
    for _ in range(steps):
        u = grid.act(th, thd)
        th, thd, cost = step(th, thd, u)
        total -= float(cost)
        torques.append(u)
    return total, torques


def run(policy) -> dict:
    import gymnasium as gym  # only here: scripts/pendulum_regret.py imports the planner without it

    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(0)
    returns = []
    for seed in range(EPISODES):
        env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            th, thd = env.unwrapped.state
            _, r, term, trunc, _ = env.step(np.array([policy(th, thd, rng)], dtype=np.float32))
            total += float(r)
            done = term or trunc
        returns.append(total)
    return {"mean": statistics.fmean(returns), "std": statistics.pstdev(returns),
            "median": statistics.median(returns), "episodes": EPISODES,
            "returns": [round(x, 2) for x in returns]}


def main() -> None:
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/core")
    grid = Grid()
    iters = grid.solve()
    planner = run(lambda th, thd, r: grid.act(th, thd))
    ref = {
        "zero_torque": run(lambda th, thd, r: 0.0),
        "random_torque": run(lambda th, thd, r: float(r.uniform(-MAX_TORQUE, MAX_TORQUE))),
        "value_iteration_planner": planner,
        "planner_settings": {"grid_theta": N_TH, "grid_theta_dot": N_THD, "actions": len(ACTIONS),
                             "gamma": GAMMA, "value_iterations": iters},
        "reset": "gymnasium Pendulum-v1 reset(seed=0..episodes-1)",
    }
    (out / "pendulum_reference_returns.json").write_text(json.dumps(ref, indent=2) + "\n")
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "returns"} if "returns" in v else v
                      for k, v in ref.items() if isinstance(v, dict)}, indent=2))


if __name__ == "__main__":
    main()
