#!/usr/bin/env python3
"""Benchmark of the IEEE volt-var environments (rz_voltvar) against the bare power-flow solve.

For each system, episodes of random actions; every step is timed twice, interleaved so both see
the same machine load: (a) `env.step(action)` on a `gym.make` env (wrappers included), and
(b) the bare `Solution.Solve()` of a second circuit of the same system after the same device
levels were written to it (untimed), i.e. the solve cost the spec measured. Resets are timed
separately. Writes JSON (default results/bench/ieee_envs.json).

    "$RZ_PYTHON" scripts/bench_ieee_envs.py [--out FILE] [--episodes N] [--episodes-8500 N]
        [--systems 13Bus,34Bus,123Bus,8500Node] [--seed S]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import rz_voltvar
from rz_voltvar.actions import to_levels
from rz_voltvar.circuit import Circuit
from rz_voltvar.loadprofiles import loadshape_dss
from rz_voltvar.systems import SYSTEMS, systems_dir

ID_OF = {v: k for k, v in rz_voltvar.ENV_IDS.items()}
# shared/specs/ieee-voltvar-env.md section 9 (measured on a project machine, dss-python 0.15.7)
SPEC_MS = {"13Bus": {"solve": 0.078, "powergym_step": 0.37, "reset": 6.5},
           "34Bus": {"solve": 0.181, "powergym_step": 0.62, "reset": 9.2},
           "123Bus": {"solve": 0.399, "powergym_step": 1.31, "reset": 11.6},
           "8500Node": {"solve": 13.1, "powergym_step": 29.4, "reset": 325.0}}  # reset: 0.25-0.40 s


def bench_system(system: str, episodes: int, seed: int) -> dict:
    env = gym.make(ID_OF[system])
    u = env.unwrapped
    info = u.info_
    bare = Circuit(info, systems_dir())
    env.action_space.seed(seed)
    step_s, solve_s, reset_s = [], [], []
    t_all = time.perf_counter()
    for ep in range(episodes):
        t0 = time.perf_counter()
        _, rinfo = env.reset(seed=seed + ep)
        reset_s.append(time.perf_counter() - t0)
        bare.compile(loadshape_dss(bare.shape_names, u.profiles.values[rinfo["profile"]]))
        bare.init_regulators()
        bare.solve_no_control()
        for _ in range(24):
            action = env.action_space.sample()
            cap, tap, bat = to_levels(u.action_mode, action, info.caps, info.regs, info.bats)
            for i in range(info.caps):
                bare.set_cap(i, int(cap[i]))
            for i in range(info.regs):
                bare.set_tap(i, int(tap[i]))
            for i in range(info.bats):
                bare.set_battery_kw(i, float(u.avail_kw[i, bat[i]]))
            t0 = time.perf_counter()
            bare.solve()
            solve_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            env.step(action)
            step_s.append(time.perf_counter() - t0)
    env_total = sum(step_s) + sum(reset_s)
    wall = time.perf_counter() - t_all
    bare.close()
    env.close()
    ms = lambda xs: round(1000 * statistics.median(xs), 4)  # noqa: E731
    out = {
        "env_id": ID_OF[system], "episodes": episodes, "steps": len(step_s),
        "solve_ms_median": ms(solve_s),
        "step_ms_median": ms(step_s), "step_ms_mean": round(1000 * statistics.fmean(step_s), 4),
        "step_over_solve_median": round(statistics.median(step_s) / statistics.median(solve_s), 3),
        "reset_ms_median": ms(reset_s),
        "steps_per_s_stepping": round(len(step_s) / sum(step_s), 1),
        "steps_per_s_with_resets": round(len(step_s) / env_total, 1),
        "bare_solve_per_s": round(len(solve_s) / sum(solve_s), 1),
        "spec_ms": SPEC_MS[system],
        "step_over_spec_solve": round(statistics.median(step_s) * 1000 / SPEC_MS[system]["solve"], 3),
        "wall_s": round(wall, 2),
        "load_shapes": u.load_profile_source,
    }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/bench/ieee_envs.json")
    ap.add_argument("--episodes", type=int, default=20, help="episodes for 13/34/123-bus")
    ap.add_argument("--episodes-8500", type=int, default=3)
    ap.add_argument("--systems", default=",".join(SYSTEMS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    systems = [s.strip() for s in args.systems.split(",") if s.strip()]
    for s in systems:
        if s not in SYSTEMS:
            ap.error(f"unknown system {s!r} (known: {', '.join(SYSTEMS)})")
    if args.episodes < 1 or args.episodes_8500 < 1:
        ap.error("episode counts must be >= 1")
    import dss

    load_before = os.getloadavg()
    results = {}
    for s in systems:
        n = args.episodes_8500 if s == "8500Node" else args.episodes
        results[s] = bench_system(s, n, args.seed)
        r = results[s]
        print(f"{s:9s} step {r['step_ms_median']:8.3f} ms (median)  bare solve {r['solve_ms_median']:8.3f} ms"
              f"  ratio {r['step_over_solve_median']:.2f}  {r['steps_per_s_stepping']:8.1f} steps/s"
              f"  ({r['steps_per_s_with_resets']:.1f} with resets)", flush=True)
    doc = {
        "what": "rz_voltvar env.step (gym.make, random actions) vs the bare OpenDSS Solve() after "
                "the same device writes, interleaved step by step",
        "command": ("\"$RZ_PYTHON\" scripts/bench_ieee_envs.py " + " ".join(sys.argv[1:])).rstrip(),
        "machine": {"cpus": os.cpu_count(), "loadavg_before": [round(x, 2) for x in load_before],
                    "loadavg_after": [round(x, 2) for x in os.getloadavg()],
                    "python": platform.python_version(), "dss_python": dss.__version__,
                    "engine": dss.DSS.Version.splitlines()[0]},
        "note_8500": rz_voltvar.SUBSTITUTE_8500,
        "systems": results,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
