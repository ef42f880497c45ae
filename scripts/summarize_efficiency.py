#!/usr/bin/env python3
"""Summarises results/efficiency (issue 32): summary.json and README.md.

    python3 scripts/summarize_efficiency.py results/efficiency

Training runs: each folder <variant>_cartpole_seed<k>/ holds the config.json and metrics.jsonl
of `rz_train train --config configs/<variant>.json` (scripts/reproduce_efficiency.sh). Per run:
the greedy evaluation (10 episodes) at every metrics line, the first env step and wall-clock
second at which it reached 200 and 475, and the last evaluation. Per variant: medians over
seeds (a seed that never reached a bar counts as not reached; the median is reported only when
most seeds reached it).

Search study: search_eval/smuzero_cartpole_seed<k>_<root><sims>.json, `rz_train eval
--search-root ROOT --simulations SIMS` of a committed agent; the mean return per root rule and
budget, per seed and the median.

Wall-clock study: wc_base_<env>_seed<k>/ and wc_head_<env>_seed<k>/ (scripts/wallclock_50k.sh),
two builds' default runs of 50k env steps: median wall-clock, the speedup, final evaluations, and
where head's time went (the metrics lines' `timing`).

NOTES.md in the folder, if there, is appended to the generated README. Standard library only.
"""

import json
import pathlib
import re
import statistics
import sys

RUN = re.compile(r"^(?P<variant>[a-z0-9_]+)_(?P<env>cartpole|pendulum)_seed(?P<seed>\d+)$")
EVAL = re.compile(r"^smuzero_cartpole_seed(?P<seed>\d+)_(?P<root>puct|gumbel)(?P<sims>\d+)\.json$")
# The bars each task's first-reach columns report (issue 32: 475 CartPole, -200 Pendulum).
BARS = {"cartpole": (200, 475), "pendulum": (-400, -200)}
ORDER = ["default", "rr1", "rr1_min500", "rr1_reanalyse", "rr2_min500", "rr1_min500_reanalyse",
         "gumbel16_rr1_min500", "puct8", "gumbel8", "puct50", "gumbel50", "puct200", "lt1", "lt2"]


def first_reach(lines: list[dict], bar: float) -> dict | None:
    for line in lines:
        if line.get("eval_return", float("-inf")) >= bar:
            return {"env_steps": line["env_steps"], "wall_s": round(line["wall_s"], 1)}
    return None


def run_summary(folder: pathlib.Path, bars: tuple) -> dict:
    lines = [json.loads(l) for l in (folder / "metrics.jsonl").read_text().splitlines() if l]
    cfg = json.loads((folder / "config.json").read_text())
    return {
        "curve": [[l["env_steps"], l.get("eval_return")] for l in lines],
        "reach": {str(b): first_reach(lines, b) for b in bars},
        "final_eval": lines[-1].get("eval_return"),
        # Steadier than one 10-episode evaluation: the mean of the last five.
        "tail_mean_eval": statistics.mean(l.get("eval_return") for l in lines[-5:]),
        "best_eval": max(l.get("eval_return", float("-inf")) for l in lines),
        "wall_s": round(lines[-1]["wall_s"], 1),
        "updates": lines[-1]["updates"],
        "env_steps": lines[-1]["env_steps"],
        "knobs": {
            "updates_per_env_step": cfg["updates_per_env_step"],
            "batch_size": cfg["batch_size"],
            "min_replay_steps": cfg["min_replay_steps"],
            "reanalyse_steps_per_iteration": cfg.get("reanalyse_steps_per_iteration", 0),
            "num_simulations": cfg["search"]["num_simulations"],
            "root": cfg["search"].get("root", "puct"),
        },
    }


def median_reach(runs: list[dict], bar: int, key: str):
    got = [r["reach"][str(bar)][key] for r in runs if r["reach"][str(bar)]]
    return statistics.median(got) if len(got) * 2 > len(runs) else None


def variants(root: pathlib.Path) -> dict:
    """{env: {variant: medians over seeds, and each run}}."""
    by: dict[str, dict[str, dict[int, dict]]] = {}
    for folder in sorted(root.iterdir()):
        m = RUN.match(folder.name)
        if m and (folder / "metrics.jsonl").is_file():
            run = run_summary(folder, BARS[m["env"]])
            by.setdefault(m["env"], {}).setdefault(m["variant"], {})[int(m["seed"])] = run
    return {env: {name: variant(vs[name], BARS[env])
                  for name in sorted(vs, key=lambda v: (ORDER.index(v) if v in ORDER else len(ORDER), v))}
            for env, vs in sorted(by.items())}


def variant(seeds: dict[int, dict], bars: tuple) -> dict:
    runs = [seeds[s] for s in sorted(seeds)]
    return {
        "seeds": sorted(seeds),
        "knobs": runs[0]["knobs"],
        "median_final_eval": statistics.median(r["final_eval"] for r in runs),
        "median_tail_mean_eval": statistics.median(r["tail_mean_eval"] for r in runs),
        "median_best_eval": statistics.median(r["best_eval"] for r in runs),
        "median_wall_s": statistics.median(r["wall_s"] for r in runs),
        "median_reach": {
            str(b): {k: median_reach(runs, b, k) for k in ("env_steps", "wall_s")} for b in bars
        },
        "reached": {str(b): sum(1 for r in runs if r["reach"][str(b)]) for b in bars},
        "median_curve": median_curve(runs),
        "runs": {str(s): seeds[s] for s in sorted(seeds)},
    }


def median_curve(runs: list[dict]) -> list:
    steps = min(len(r["curve"]) for r in runs)
    return [
        [runs[0]["curve"][i][0], statistics.median(r["curve"][i][1] for r in runs)]
        for i in range(steps)
    ]


def search_study(root: pathlib.Path) -> dict:
    table: dict[str, dict[int, dict[int, float]]] = {}
    folder = root / "search_eval"
    for f in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        m = EVAL.match(f.name)
        if m:
            rep = json.loads(f.read_text())
            table.setdefault(m["root"], {}).setdefault(int(m["sims"]), {})[int(m["seed"])] = rep["mean"]
    return {
        root_rule: {
            str(sims): {"per_seed": {str(s): v for s, v in sorted(seeds.items())},
                        "median": statistics.median(seeds.values())}
            for sims, seeds in sorted(by_sims.items())
        }
        for root_rule, by_sims in sorted(table.items(), key=lambda kv: kv[0] != "puct")
    }


CROSS = re.compile(r"^(?P<trained>puct8|gumbel8)_cartpole_seed(?P<seed>\d+)_(?P<root>puct|gumbel)8\.json$")


def cross_study(root: pathlib.Path) -> dict:
    """{trained: {acting root: {per_seed, median}}} from cross_eval/."""
    table: dict[str, dict[str, dict[int, float]]] = {}
    folder = root / "cross_eval"
    for f in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        m = CROSS.match(f.name)
        if m:
            mean = json.loads(f.read_text())["mean"]
            table.setdefault(m["trained"], {}).setdefault(m["root"], {})[int(m["seed"])] = mean
    return {t: {r: {"per_seed": {str(k): v for k, v in sorted(s.items())}, "median": statistics.median(s.values())}
                for r, s in sorted(by.items(), key=lambda kv: kv[0] != "puct")}
            for t, by in sorted(table.items(), key=lambda kv: kv[0] != "puct8")}


def deadline_study(root: pathlib.Path) -> list:
    folder = root / "deadline"
    rows = [json.loads(f.read_text()) for f in sorted(folder.glob("*ms.json"))] if folder.is_dir() else []
    for r in rows:
        r["mean_return"] = statistics.mean(r["returns"]) if r["returns"] else None
        a = r["agent"]
        r["searched_share"] = a["search_actions"] / a["actions"] if a.get("actions") else None
    return sorted(rows, key=lambda r: (r["root"] != "puct", r["deadline_ms"]))


def phase_seconds(folder: pathlib.Path) -> dict | None:
    """The run's `timing` objects summed over its metrics lines (None before they were logged)."""
    lines = [json.loads(l) for l in (folder / "metrics.jsonl").read_text().splitlines() if l]
    timed = [l["timing"] for l in lines if "timing" in l]
    if len(timed) != len(lines) or not timed:
        return None
    keys = ("collect_s", "learn_s", "reanalyse_s", "eval_s")
    return {k: round(sum(t[k] for t in timed), 1) for k in keys} | {
        "max_snapshot_lag_updates": max(t["max_snapshot_lag_updates"] for t in timed)}


def wallclock_study(root: pathlib.Path, vs_by_env: dict) -> list:
    """wc_base against wc_head per task (scripts/wallclock_50k.sh): medians over seeds."""
    rows = []
    for env, vs in vs_by_env.items():
        base, head = vs.get("wc_base"), vs.get("wc_head")
        if not base or not head:
            continue
        phases = [phase_seconds(root / f"wc_head_{env}_seed{s}") for s in head["seeds"]]
        rows.append({
            "env": env, "seeds": [len(base["seeds"]), len(head["seeds"])],
            "base_wall_s": base["median_wall_s"], "head_wall_s": head["median_wall_s"],
            "speedup": round(base["median_wall_s"] / head["median_wall_s"], 2),
            "base_final_eval": base["median_final_eval"], "head_final_eval": head["median_final_eval"],
            "base_last5_eval": base["median_tail_mean_eval"], "head_last5_eval": head["median_tail_mean_eval"],
            "head_phases_s": {k: statistics.median(p[k] for p in phases) for k in phases[0]}
            if all(phases) else None,
        })
    return rows


def wallclock_table(rows: list) -> list[str]:
    out = ["", "## Wall-clock per 50,000 env steps", "",
           "`RZ_BASE_BIN=... bash scripts/wallclock_50k.sh`: each task's default run, 50k env steps, seeds 0–2,",
           "one run at a time; `base` is a build of the commit before this issue's work (1f83105), `head`",
           "today's build with `configs/both_cores.json` (learner on 2 threads, Reanalyse beside it). Medians",
           "over seeds; `head` phases: seconds summed over the run (its `timing`).", "",
           "| task | base s | head s | speedup | final eval base / head | last 5 evals base / head "
           "| head: collect / learn / reanalyse / eval s |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        p = r["head_phases_s"]
        ph = "–" if not p else " / ".join(fmt(p[k]) for k in ("collect_s", "learn_s", "reanalyse_s", "eval_s"))
        out.append(f"| {r['env']} | {fmt(r['base_wall_s'])} | {fmt(r['head_wall_s'])} | {r['speedup']:.2f}× | "
                   f"{fmt(r['base_final_eval'], 1)} / {fmt(r['head_final_eval'], 1)} | "
                   f"{fmt(r['base_last5_eval'], 1)} / {fmt(r['head_last5_eval'], 1)} | {ph} |")
    return out


def fmt(x, nd=0):
    return "–" if x is None else f"{x:,.{nd}f}"


def training_table(env: str, vs: dict) -> list[str]:
    lo, hi = BARS[env]
    out = [f"## Training: {env}", "",
           f"| variant | updates/step | batch | reanalyse | sims | root | steps to {lo} | s to {lo} "
           f"| steps to {hi} | best eval | last 5 evals | final eval | wall s |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, v in vs.items():
        k, r_lo, r_hi = v["knobs"], v["median_reach"][str(lo)], v["median_reach"][str(hi)]
        n = len(v["seeds"])
        out.append(
            f"| {name} | {k['updates_per_env_step']} | {k['batch_size']} | "
            f"{k['reanalyse_steps_per_iteration']} | {k['num_simulations']} | {k['root']} | "
            f"{fmt(r_lo['env_steps'])} ({v['reached'][str(lo)]}/{n}) | {fmt(r_lo['wall_s'])} | "
            f"{fmt(r_hi['env_steps'])} ({v['reached'][str(hi)]}/{n}) | "
            f"{fmt(v['median_best_eval'], 1)} | {fmt(v['median_tail_mean_eval'], 1)} | "
            f"{fmt(v['median_final_eval'], 1)} | {fmt(v['median_wall_s'])} |"
        )
    steps = [x for x, _ in max((v["median_curve"] for v in vs.values()), key=len)]
    out += ["", "Median evaluation return by env steps (thousands):", "",
            "| variant | " + " | ".join(f"{x / 1000:.0f}" for x in steps) + " |",
            "|---|" + "---|" * len(steps)]
    for name, v in vs.items():
        vals = [fmt(y) for _, y in v["median_curve"]]
        out.append(f"| {name} | " + " | ".join(vals) + " |")
    return out


def readme(summary: dict, root: pathlib.Path) -> str:
    out = [
        "# Sample efficiency and the Gumbel root (issue 32)",
        "",
        "Generated by `python3 scripts/summarize_efficiency.py results/efficiency` from the runs of",
        "`bash scripts/reproduce_efficiency.sh`: CartPole-v1 12,000 env steps with a greedy evaluation",
        "(10 episodes) every 1,000, Pendulum-v1 30,000 with one every 2,000; seeds 0–2; variants are",
        "the JSON overlays in `configs/`. Medians over seeds; \"–\": most seeds never reached the bar;",
        "\"last 5 evals\": the mean of a run's last five evaluations (steadier than the final one).",
        "Wall-clock on the 2-core machine, up to three runs at a time. JSON: `summary.json`.",
        "",
    ]
    for env, vs in summary["variants"].items():
        out += training_table(env, {k: v for k, v in vs.items() if not k.startswith("wc_")}) + [""]
    if summary.get("wallclock"):
        out += wallclock_table(summary["wallclock"]) + [""]
    study = summary["search"]
    if study:
        sims = sorted({int(s) for r in study.values() for s in r})
        out += ["", "## Root rule at evaluation", "",
                "The committed S-MuZero CartPole agents of `results/robust_protocols` (trained with pUCT,",
                "50 simulations), 20 episodes, seed 12345, evaluated with each root rule and budget",
                "(`rz_train eval --search-root R --simulations S`). Mean return per seed, then the median.",
                "",
                "| root | " + " | ".join(f"{s} sims" for s in sims) + " |",
                "|---|" + "---|" * len(sims)]
        for rule, by in study.items():
            cells = []
            for s in sims:
                c = by.get(str(s))
                cells.append("–" if c is None else
                             " / ".join(fmt(v, 1) for v in c["per_seed"].values()) + f" (med {fmt(c['median'], 1)})")
            out.append(f"| {rule} | " + " | ".join(cells) + " |")
    if summary.get("cross"):
        out += ["", "### Which rule trained the agent, which one acts", "",
                "The puct8 and gumbel8 CartPole agents above (12k env steps), each evaluated at 8 simulations",
                "with both root rules (20 episodes, seed 12345): mean return per seed, then the median.", "",
                "| trained with | acting with pUCT | acting with Gumbel |", "|---|---|---|"]
        for trained, by in summary["cross"].items():
            cells = [" / ".join(fmt(v, 1) for v in by[r]["per_seed"].values()) + f" (med {fmt(by[r]['median'], 1)})"
                     if r in by else "–" for r in ("puct", "gumbel")]
            out.append(f"| {trained} | {cells[0]} | {cells[1]} |")
    if summary["deadline"]:
        out += ["", "## The node's deadline", "",
                "`bash scripts/deadline_curve.sh`: the CartPole drill (committed checkpoint, lockstep, no",
                "attack, 5 episodes), rz_agent at 50 simulations with anytime search, per root rule and",
                "deadline (`--deadline-ms`; 0.2 ms of it kept back for the publish).", "",
                "| root | deadline ms | mean return | searched answers | fallbacks | simulations p50 "
                "| stopped at deadline | p99 ms |",
                "|---|---|---|---|---|---|---|---|"]
        for r in summary["deadline"]:
            a = r["agent"]
            out.append(
                f"| {r['root']} | {r['deadline_ms']} | {fmt(r['mean_return'], 1)} | "
                f"{a['search_actions']:,} / {a['actions']:,} ({100 * (r['searched_share'] or 0):.1f} %) | "
                f"{a['fallback_actions']:,} | {fmt(a['simulations_p50'])} | {a['truncated_searches']:,} | "
                f"{fmt(a['latency_p99_ms'], 2)} |")
    notes = root / "NOTES.md"
    if notes.is_file():
        out += ["", notes.read_text().rstrip()]
    return "\n".join(out) + "\n"


def main() -> None:
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/efficiency")
    summary = {"variants": variants(root), "search": search_study(root),
               "deadline": deadline_study(root), "cross": cross_study(root)}
    summary["wallclock"] = wallclock_study(root, summary["variants"])
    summary["what"] = ("per task and variant, medians over seeds: env steps to first reach each bar, "
                       "best and final greedy evaluation")
    summary["table"] = [
        {"env": env, "variant": name, "seeds": len(v["seeds"]),
         **{f"steps_to_{b}": v["median_reach"][b]["env_steps"] for b in v["median_reach"]},
         "best_eval": v["median_best_eval"], "last5_mean_eval": v["median_tail_mean_eval"],
         "final_eval": v["median_final_eval"]}
        for env, vs in summary["variants"].items() for name, v in vs.items()]
    summary["table"] += [{"env": r["env"], "variant": "wallclock_50k", "speedup": r["speedup"],
                          "base_wall_s": r["base_wall_s"], "head_wall_s": r["head_wall_s"],
                          "base_final_eval": r["base_final_eval"], "head_final_eval": r["head_final_eval"]}
                         for r in summary["wallclock"]]
    (root / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (root / "README.md").write_text(readme(summary, root))
    print(f"wrote {root / 'summary.json'} and {root / 'README.md'}")


if __name__ == "__main__":
    main()
