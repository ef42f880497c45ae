#!/usr/bin/env python3
"""Where a Pendulum agent loses return (issue 2): regret against a near-optimal planner from the
same start states, and how the agent acts.

    pendulum_regret.py RUN OUT_JSON [--bin-dir DIR] [--episodes 50] [--seed 12345]

Evaluates RUN greedily with `rz_train eval --record` (the same episodes as the study's
50-episode eval), reads the bag back with `rz_bags cat` (scripts/pendulum_replay.py), and for
every episode runs the value-iteration planner of scripts/pendulum_reference_returns.py from the episode's recorded
start state (theta = atan2(sin, cos) of the first clean observation, theta_dot). OUT_JSON gets,
per episode: start state, agent and planner returns, regret (planner minus agent), the share of
steps with |torque| > 1.9 (max 2) for agent and planner, the agent's mean |torque|, and the mean largest visit share of the root
search (1/K = a flat search). The summary splits the regret by the sign of the start angle,
which exposes a swing-up learned in one direction only. numpy only: run with any python that has
it (the sim-bridge venv does).
"""

import argparse
import json
import math
import pathlib
import statistics
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import pendulum_reference_returns as ref  # noqa: E402
import rzenv  # noqa: E402
from pendulum_replay import replay  # noqa: E402

SATURATED = 1.9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=pathlib.Path)
    ap.add_argument("out", type=pathlib.Path)
    ap.add_argument("--bin-dir", type=pathlib.Path, default=rzenv.bin_dir())
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=12345)
    a = ap.parse_args()
    eps, eval_mean = replay(a.bin_dir, str(a.run), a.episodes, a.seed)
    for e in eps.values():
        c, s, thd = e["obs"][0]
        e["start"] = (math.atan2(s, c), thd)
        e["top_share"] = [max(info["visit_policy"]) for info in e["search"]]
    grid = ref.Grid()
    grid.solve()
    rows = []
    for k, e in sorted(eps.items()):
        th, thd = e["start"]
        plan, plan_torques = ref.planner_episode(grid, th, thd, len(e["torques"]))
        u = np.abs(np.array(e["torques"]))
        rows.append({"episode": k, "theta0": th, "theta_dot0": thd, "agent": e["return"], "planner": plan,
                     "regret": plan - e["return"], "saturated_share": float(np.mean(u > SATURATED)),
                     "mean_abs_torque": float(np.mean(u)),
                     "planner_saturated_share": float(np.mean(np.abs(plan_torques) > SATURATED)),
                     "top_visit_share": float(np.mean(e["top_share"]))})

    def mean(key, sel=lambda r: True):
        vals = [r[key] for r in rows if sel(r)]
        return statistics.fmean(vals) if vals else None

    summary = {
        "run": str(a.run), "episodes": len(rows), "eval_seed": a.seed,
        "agent_mean": mean("agent"), "eval_report_mean": eval_mean, "planner_mean": mean("planner"),
        "regret_mean": mean("regret"),
        "regret_mean_theta0_negative": mean("regret", lambda r: r["theta0"] < 0),
        "regret_mean_theta0_positive": mean("regret", lambda r: r["theta0"] >= 0),
        "episodes_regret_over_50": sum(r["regret"] > 50 for r in rows),
        "saturated_share_agent": mean("saturated_share"),
        "mean_abs_torque_agent": mean("mean_abs_torque"),
        "saturated_share_planner": mean("planner_saturated_share"),
        "top_visit_share": mean("top_visit_share"),
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"summary": summary, "per_episode": rows}, indent=2) + "\n")
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
