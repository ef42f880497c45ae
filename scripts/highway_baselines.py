#!/usr/bin/env python3
"""Floor returns of highway-env tasks: constant meta-actions and a uniform random policy, so the
agents of results/robots have something to be read against (issue 27: highway-fast above a
constant "idle" action).

Policies (DiscreteMetaAction; the index of each name is read from the env, not assumed):
  idle      IDLE every step (keep lane and target speed)
  faster    FASTER every step
  slower    SLOWER every step
  random    a uniform sample of the action space every step (action_space.seed(seed))

Episode e is reset with seed `seed + e`. The agents' evaluation (`rz_train eval --seed 12345`)
draws its own reset seeds, so agents and floors are compared as population means, each with
its standard deviation and standard error. Writes OUT/baselines.json and OUT/README.md (default
results/highway_baselines).

    "$RZ_PYTHON" scripts/highway_baselines.py [--out DIR] [--seed S] [--episodes N]
        [--envs highway-fast-v0,...]
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway-env ids)

CONSTANT = {"idle": "IDLE", "faster": "FASTER", "slower": "SLOWER"}
POLICIES = (*CONSTANT, "random")


def meta_action(env: gym.Env, name: str) -> int:
    """The index of the meta-action `name` in this env's DiscreteMetaAction."""
    indexes = getattr(env.unwrapped.action_type, "actions_indexes", None)
    if not indexes or name not in indexes:
        raise SystemExit(f"{env.spec.id}: no meta-action {name!r} (action type "
                         f"{type(env.unwrapped.action_type).__name__})")
    return int(indexes[name])


def run_policy(env: gym.Env, policy: str, episodes: int, seed: int) -> dict:
    fixed = meta_action(env, CONSTANT[policy]) if policy in CONSTANT else None
    env.action_space.seed(seed)
    returns, lengths, crashes = [], [], 0
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        ret, steps, done, info = 0.0, 0, False, {}
        while not done:
            action = fixed if fixed is not None else env.action_space.sample()
            _, r, term, trunc, info = env.step(action)
            ret, steps, done = ret + float(r), steps + 1, term or trunc
        crashes += bool(info.get("crashed", False))
        returns.append(ret)
        lengths.append(steps)
    std = statistics.pstdev(returns)
    return {"episodes": episodes, "seeds": [seed, seed + episodes - 1],
            "mean": statistics.fmean(returns), "std": std, "stderr": std / math.sqrt(episodes),
            "min": min(returns), "max": max(returns), "mean_length": statistics.fmean(lengths),
            "crash_rate": crashes / episodes, "returns": returns}


def readme(results: dict, args: argparse.Namespace, wall: float) -> str:
    lines = [
        "# highway-env baselines (floors)",
        "",
        "Episode returns (sum of per-step rewards; higher is better) of constant meta-actions and a",
        "uniform random policy. Produced by",
        "",
        "```",
        "\"$RZ_PYTHON\" scripts/highway_baselines.py",
        "```",
        "",
        f"in {wall:.0f} s; episode e is reset with seed {args.seed} + e; per-episode returns are in",
        "`baselines.json`. Read an agent's 10-episode evaluation against the mean and its standard",
        "error: the agent's evaluation draws other reset seeds.",
        "",
        "| env id | policy | episodes | mean return ± std | stderr | min | max | mean length | crash rate |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for env_id, by_policy in results.items():
        for policy, r in by_policy.items():
            lines.append(f"| {env_id} | {policy} | {r['episodes']} | {r['mean']:.3f} ± {r['std']:.3f} | "
                         f"{r['stderr']:.3f} | {r['min']:.3f} | {r['max']:.3f} | {r['mean_length']:.1f} | "
                         f"{r['crash_rate']:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("results/highway_baselines"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--envs", default="highway-fast-v0")
    args = p.parse_args()
    if args.episodes < 1:
        raise SystemExit("--episodes must be at least 1")
    start = time.monotonic()
    results: dict = {}
    for env_id in args.envs.split(","):
        env = gym.make(env_id)
        results[env_id] = {pol: run_policy(env, pol, args.episodes, args.seed) for pol in POLICIES}
        env.close()
        for pol, r in results[env_id].items():
            print(f"{env_id} {pol}: {r['mean']:.3f} ± {r['std']:.3f} (crash rate {r['crash_rate']:.2f})",
                  file=sys.stderr)
    wall = time.monotonic() - start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "baselines.json").write_text(json.dumps(
        {"seed": args.seed, "episodes": args.episodes, "wall_s": round(wall, 1), "results": results},
        indent=1) + "\n")
    (args.out / "README.md").write_text(readme(results, args, wall))
    return 0


if __name__ == "__main__":
    sys.exit(main())
