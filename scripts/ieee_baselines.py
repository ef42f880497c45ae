#!/usr/bin/env python3
"""Floor returns of the IEEE volt-var environments (rz_voltvar): fixed and random policies over
every load profile of each system, so later agents' numbers have something to be read against.

Policies (hybrid action space):
  do-nothing     keep the reset state: every capacitor closed, every tap at index 32 (ratio
                 1.1, the reset value), batteries idle. No control cost; heavy overvoltage.
  hold-mid-taps  taps held at index 16 (ratio 1.0) from step 1, capacitors closed, batteries
                 idle (the spec's scale check: -6.43 on 34-bus, -7.26 on 123-bus, profile 0).
  random         a uniform sample of the action space every step (action_space.seed(seed)).

Every episode e uses profile e (all profiles of the system, in order). Writes
OUT/baselines.json and OUT/README.md (default results/ieee_baselines).

    "$RZ_PYTHON" scripts/ieee_baselines.py [--out DIR] [--seed S] [--systems 13Bus,34Bus,...]
        [--max-episodes N]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import rz_voltvar
from rz_voltvar.actions import from_levels
from rz_voltvar.systems import SYSTEMS

ID_OF = {v: k for k, v in rz_voltvar.ENV_IDS.items()}
POLICIES = ("do-nothing", "hold-mid-taps", "random")


def run_policy(env: gym.Env, policy: str, episodes: int, seed: int) -> dict:
    u = env.unwrapped
    i = u.info_
    fixed = {"do-nothing": from_levels("hybrid", np.ones(i.caps), np.full(i.regs, 32), np.full(i.bats, 16)),
             "hold-mid-taps": from_levels("hybrid", np.ones(i.caps), np.full(i.regs, 16),
                                          np.full(i.bats, 16))}.get(policy)
    env.action_space.seed(seed)
    returns, parts = [], {"power_reward": [], "vol_reward": [], "ctrl_reward": []}
    unconverged = 0
    for ep in range(episodes):
        env.reset(seed=seed + ep, options={"profile": ep})
        ret, sums, done = 0.0, dict.fromkeys(parts, 0.0), False
        while not done:
            _, r, done, _, info = env.step(fixed if fixed is not None else env.action_space.sample())
            ret += r
            unconverged += not info["converged"]
            for k in sums:
                sums[k] += info[k]
        returns.append(ret)
        for k in parts:
            parts[k].append(sums[k])
    return {"episodes": episodes, "profiles": list(range(episodes)),
            "mean": statistics.fmean(returns), "std": statistics.pstdev(returns),
            "min": min(returns), "max": max(returns), "returns": returns,
            "mean_terms": {k: statistics.fmean(v) for k, v in parts.items()},
            "unconverged_steps": unconverged}


def readme(doc: dict) -> str:
    rows = ["| system | env id | policy | episodes | mean return ± std | min | max | "
            "mean loss term | mean voltage term | mean control term |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for s, r in doc["systems"].items():
        for p in POLICIES:
            x = r["policies"][p]
            t = x["mean_terms"]
            star = " *" if r["substitute_load_shapes"] else ""
            rows.append(f"| {s}{star} | {r['env_id']} | {p} | {x['episodes']} | {x['mean']:.3f} ± "
                        f"{x['std']:.3f} | {x['min']:.3f} | {x['max']:.3f} | {t['power_reward']:.3f} | "
                        f"{t['vol_reward']:.3f} | {t['ctrl_reward']:.3f} |")
    return f"""# IEEE volt-var baselines (floors)

Episode returns (sum of 24 hourly rewards; higher is better) of three fixed / random policies
on every load profile of each system (episode e = profile e). Produced by

```
{doc['command']}
```

in {doc['wall_s']:.0f} s (dss-python {doc['dss_python']}); the full per-episode returns are in
`baselines.json`. Policies: **do-nothing** keeps the reset state (capacitors closed, taps at
index 32 = ratio 1.1, batteries idle: no control cost, heavy overvoltage); **hold-mid-taps**
holds the taps at index 16 (ratio 1.0), capacitors closed, batteries idle; **random** samples
the hybrid action space uniformly each step (seed {doc['seed']}). The "terms" columns split the
mean return into its loss (−w_p·loss ratio), voltage-violation and control-cost parts.

{chr(10).join(rows)}

\\* **8500-node uses SUBSTITUTE load shapes**: {rz_voltvar.SUBSTITUTE_8500}

Semantics (reward weights, action mapping, profiles): `sim_bridge/rz_voltvar/README.md`.
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/ieee_baselines")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--systems", default=",".join(SYSTEMS))
    ap.add_argument("--max-episodes", type=int, default=0, help="cap per system (0: all profiles)")
    args = ap.parse_args()
    systems = [s.strip() for s in args.systems.split(",") if s.strip()]
    for s in systems:
        if s not in SYSTEMS:
            ap.error(f"unknown system {s!r} (known: {', '.join(SYSTEMS)})")
    import dss

    t0 = time.perf_counter()
    doc = {"command": ("\"$RZ_PYTHON\" scripts/ieee_baselines.py " + " ".join(sys.argv[1:])).rstrip(),
           "seed": args.seed, "dss_python": dss.__version__, "systems": {}}
    for s in systems:
        env = gym.make(ID_OF[s])
        u = env.unwrapped
        n = u.num_profiles if args.max_episodes <= 0 else min(args.max_episodes, u.num_profiles)
        entry = {"env_id": ID_OF[s], "num_profiles": u.num_profiles,
                 "load_shapes": u.load_profile_source,
                 "substitute_load_shapes": u.substitute_load_shapes, "policies": {}}
        for p in POLICIES:
            entry["policies"][p] = run_policy(env, p, n, args.seed)
            x = entry["policies"][p]
            print(f"{s:9s} {p:14s} {x['mean']:10.3f} ± {x['std']:.3f} over {n} episodes", flush=True)
        env.close()
        doc["systems"][s] = entry
    doc["wall_s"] = round(time.perf_counter() - t0, 1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "baselines.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "README.md").write_text(readme(doc))
    print(f"wrote {out / 'baselines.json'} and {out / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
