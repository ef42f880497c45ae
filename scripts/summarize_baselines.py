#!/usr/bin/env python3
"""Summarises results/baselines/ (made by scripts/reproduce_baselines.sh) as Markdown, and
writes summary.json beside it.

    python3 scripts/summarize_baselines.py results/baselines > results/baselines/README.md

Each folder <algo>_<env>_seed<k>/ holds the agent (`agent/`: `rz_train baseline`'s folder) and
its `rz_train robustness` report (`report/report.json`, format 2). Per agent: the natural return,
the seen row (an ATLA agent's own final training adversary), the adaptive worst case (the
minimum over the portfolio trained or searched against that agent) and the worse random noise;
then medians over seeds per algorithm. Beside them, for context only, the MuZero agents of
results/robust_pendulum_100k at the same eps and budget, judged under the older protocol (one
PPO and one DDPG judge, not the portfolio; a portfolio minimum is at or below it).
"""

from __future__ import annotations

import json
import pathlib
import re
import statistics
import sys

RUN = re.compile(r"^(?P<algo>[a-z-]+)_(?P<env>[a-z0-9-]+)_seed(?P<seed>\d+)$")
CONTEXT = pathlib.Path("results/robust_pendulum_100k/summary.json")


def load(folder: pathlib.Path) -> list[dict]:
    rows = []
    for rep in sorted(folder.glob("*/report/report.json")):
        m = RUN.match(rep.parent.parent.name)
        if not m:
            continue
        r = json.loads(rep.read_text())
        at = r["at"][0]
        seen = at["seen"][0]["mean"] if at["seen"] else None
        rows.append({
            "run": rep.parent.parent.name, "algo": m["algo"], "env": m["env"], "seed": int(m["seed"]),
            "eps": at["eps"], "eps_unit": r["eps_unit"], "episodes": r["episodes"],
            "agent_env_steps": r["agent_env_steps"], "natural": r["natural"]["mean"], "seen": seen,
            "adaptive": at["adaptive_worst"]["mean"], "adaptive_by": at["adaptive_worst"]["attack"],
            "still_improving": at["adaptive_worst"].get("still_improving", False),
            "random": at["random_worst"]["mean"], "skipped": at.get("skipped", []),
            "members": {a["attack"]: a["mean"] for a in at["adaptive"]},
        })
    return rows


def fmt(x) -> str:
    return "–" if x is None else f"{x:.1f}"


def median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def context_rows(env: str) -> list[str]:
    if not CONTEXT.is_file():
        return []
    s = json.loads(CONTEXT.read_text()).get(env, {})
    out = []
    for algo, v in sorted(s.items()):
        out.append(f"| {algo} (MuZero, older protocol) | {len(v['seeds'])} | {v['natural']['median']:.1f} | – "
                   f"| {v['worst-case']['median']:.1f} (one PPO judge) | {v['random']['median']:.1f} (uniform) |")
    return out


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit("usage: summarize_baselines.py FOLDER")
    folder = pathlib.Path(sys.argv[1])
    rows = load(folder)
    by_algo: dict[str, list[dict]] = {}
    for r in rows:
        by_algo.setdefault((r["env"], r["algo"]), []).append(r)
    medians = []
    for (env, algo), rs in sorted(by_algo.items()):
        medians.append({"env": env, "algo": algo, "seeds": [r["seed"] for r in rs],
                        **{k: median([r[k] for r in rs]) for k in ("natural", "seen", "adaptive", "random")}})
    (folder / "summary.json").write_text(json.dumps({"runs": rows, "medians": medians}, indent=1) + "\n")
    out = ["# Model-free baselines: PPO and ATLA-PPO (issue 29)\n",
           "Made by `bash scripts/reproduce_baselines.sh` (figures read from the reports; `summary.json` holds them).",
           "Agents: `rz_train baseline` (MLP actor and critic of width 64, tanh-squashed Gaussian, the project's PPO;",
           "ATLA-PPO alternates one agent iteration and one iteration of a PPO observation adversary, its eps the judged",
           "one). Judged by `rz_train robustness`: natural; seen (an ATLA agent's own final training adversary); adaptive",
           "(the minimum over 3 PPO seeds x 2 settings, DDPG, each 50k env steps, and every corner of the eps-box, each",
           "trained or searched against that very agent); random (the worse of uniform and Gaussian). The white-box mad",
           "reads a MuZero agent's networks and is left out for these agents (each report says so). Not the published",
           "ATLA-PPO: no LSTM and no SA regulariser.\n"]
    for env in sorted({r["env"] for r in rows}):
        out += [f"## {env}\n", "Medians over seeds:\n",
                "| agent | seeds | natural | seen | adaptive worst | random worst |", "|---|---|---|---|---|---|"]
        for m in (m for m in medians if m["env"] == env):
            out.append(f"| {m['algo']} | {len(m['seeds'])} | {fmt(m['natural'])} | {fmt(m['seen'])} "
                       f"| {fmt(m['adaptive'])} | {fmt(m['random'])} |")
        out += context_rows(env)
        out += ["", "Per agent:\n",
                "| run | eps | agent env steps | natural | seen | adaptive worst (by) | random worst |",
                "|---|---|---|---|---|---|---|"]
        for r in (r for r in rows if r["env"] == env):
            flag = ", still improving" if r["still_improving"] else ""
            out.append(f"| {r['run']} | {r['eps']} {r['eps_unit']} | {r['agent_env_steps']} | {fmt(r['natural'])} "
                       f"| {fmt(r['seen'])} | {fmt(r['adaptive'])} ({r['adaptive_by']}{flag}) | {fmt(r['random'])} |")
        out.append("")
    print("\n".join(out))


if __name__ == "__main__":
    main()
