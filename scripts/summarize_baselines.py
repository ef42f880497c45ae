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

RUN = re.compile(r"^(?P<algo>[a-z0-9.-]+)_(?P<env>[a-z0-9-]+)_seed(?P<seed>\d+)$")
CONTEXT = pathlib.Path("results/robust_pendulum_100k/summary.json")


def load(folder: pathlib.Path) -> list[dict]:
    """One row per agent and judged eps."""
    rows = []
    for rep in sorted(folder.glob("*/report/report.json")):
        m = RUN.match(rep.parent.parent.name)
        if not m:
            continue
        r = json.loads(rep.read_text())
        for at in r["at"]:
            rows.append({
                "run": rep.parent.parent.name, "algo": m["algo"], "env": m["env"], "seed": int(m["seed"]),
                "eps": at["eps"], "eps_unit": r["eps_unit"], "episodes": r["episodes"],
                "agent_env_steps": r["agent_env_steps"], "natural": r["natural"]["mean"],
                "seen": at["seen"][0]["mean"] if at["seen"] else None,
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


PROTOCOLS = pathlib.Path("results/robust_protocols/summary.json")
HOPPER = pathlib.Path("results/defenses_hopper/summary.json")


def context_rows(env: str) -> list[str]:
    """The MuZero agents judged elsewhere on the same task, eps and budget: CartPole under the
    same protocol (results/robust_protocols), Hopper too (results/defenses_hopper, undefended),
    Pendulum only under the older single-judge one (results/robust_pendulum_100k)."""
    out = []
    if env == "cartpole" and PROTOCOLS.is_file():
        s = json.loads(PROTOCOLS.read_text())["cartpole"]
        for eps in ("0.2", "0.05"):
            for algo in ("robustzero", "smuzero", "smuzero-random", "smuzero-worst"):
                a, nat = s["at"].get(eps, {}).get(algo), s["natural"].get(algo)
                if not a or not nat:
                    continue
                seen = a.get("seen", {}).get("median")
                out.append(f"| {eps} raw | {algo} (MuZero, `robust_protocols/`) | {a['adaptive']['n']} "
                           f"| {nat['median']:.1f} | {fmt(seen)} | {a['adaptive']['median']:.1f} "
                           f"| {a['random']['median']:.1f} |")
    if env == "hopper" and HOPPER.is_file():
        for m in json.loads(HOPPER.read_text())["table"]:
            if m["defense"] == "none":
                out.append(f"| 0.075 std | {m.get('algo', 'smuzero')} (MuZero, `defenses_hopper/`) | {len(m['seeds'])} "
                           f"| {m['natural']:.1f} | – | {m['adaptive']:.1f} | {m['random']:.1f} |")
    if env == "pendulum" and CONTEXT.is_file():
        for algo, v in sorted(json.loads(CONTEXT.read_text()).get(env, {}).items()):
            out.append(f"| {v['eps'][0]} raw | {algo} (MuZero, older protocol) | {len(v['seeds'])} "
                       f"| {v['natural']['median']:.1f} | – | {v['worst-case']['median']:.1f} (one PPO judge) "
                       f"| {v['random']['median']:.1f} (uniform) |")
    return out


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit("usage: summarize_baselines.py FOLDER")
    folder = pathlib.Path(sys.argv[1])
    rows = load(folder)
    by_algo: dict[tuple, list[dict]] = {}
    for r in rows:
        by_algo.setdefault((r["env"], r["eps"], r["algo"]), []).append(r)
    medians = []
    for (env, eps, algo), rs in sorted(by_algo.items(), key=lambda kv: (kv[0][0], -kv[0][1], kv[0][2])):
        medians.append({"env": env, "eps": eps, "eps_unit": rs[0]["eps_unit"], "algo": algo,
                        "seeds": [r["seed"] for r in rs],
                        **{k: median([r[k] for r in rs]) for k in ("natural", "seen", "adaptive", "random")}})
    what = "per task and baseline: medians over seeds of the natural, seen, adaptive-worst and random-worst returns"
    summary = {"what": what, "table": medians, "runs": rows}
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    out = ["# Model-free baselines: PPO and ATLA-PPO (issue 29)\n",
           "Made by `bash scripts/reproduce_baselines.sh` (figures read from the reports; `summary.json` holds them).",
           "Agents: `rz_train baseline` (MLP actor and critic of width 64, a tanh-squashed Gaussian policy or, on",
           "CartPole, a categorical one; the project's PPO; ATLA-PPO alternates one agent iteration and one iteration of",
           "a PPO observation adversary). Judged by `rz_train robustness`: CartPole and Pendulum with",
           "results/robust_protocols' portfolio (3 PPO seeds x 2 settings, DDPG, all corners of the eps-box, 50",
           "episodes), Hopper with results/defenses_hopper's (2 PPO seeds x 2 settings, DDPG, 16 random corners, 10",
           "episodes), 50k env steps per learned attacker: natural; seen (an ATLA agent's own final training",
           "adversary); adaptive (the minimum over the portfolio, each member trained or searched against that very",
           "agent); random (the worse of uniform and Gaussian). The white-box mad reads a MuZero agent's networks",
           "and is left out for these agents (each report says so). The Pendulum MuZero agents have only the older",
           "single-judge figures (their weights are not committed): context, not the same protocol. Not the published",
           "ATLA-PPO: no LSTM and no SA regulariser. `atla-ppo` meets its adversary at full eps from the first step;",
           "`atla-ppo-ramp` grows eps linearly from 0 over the first half of the budget (`eps_ramp_steps`, SA-PPO's",
           "schedule); `-epsE` names agents trained at E instead of the task's eps (`TRAIN_EPS=E`). The MuZero rows",
           "come from the folders named in them, at the same agent env-step budget.\n"]
    for env in sorted({r["env"] for r in rows}):
        out += [f"## {env}\n", "Medians over seeds:\n",
                "| ε | agent | seeds | natural | seen | adaptive worst | random worst |",
                "|---|---|---|---|---|---|---|"]
        for m in (m for m in medians if m["env"] == env):
            out.append(f"| {m['eps']} {m['eps_unit']} | {m['algo']} | {len(m['seeds'])} | {fmt(m['natural'])} "
                       f"| {fmt(m['seen'])} | {fmt(m['adaptive'])} | {fmt(m['random'])} |")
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
