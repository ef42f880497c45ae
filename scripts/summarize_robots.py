#!/usr/bin/env python3
"""Writes results/robots/README.md and summary.json from the *_eval.json and *_metrics.jsonl
files there (stdlib only): the greedy evaluation of every run, its learning curve at every
50,000 env steps, its training wall clock, and each task's target from issue 27 with the
median agent's distance to it.

Usage: summarize_robots.py FOLDER PRODUCING_COMMAND
"""

import json
import pathlib
import statistics
import sys

# Natural-return targets of issue 27 (median of 3 seeds): MuJoCo at 300k env steps (a share of
# the target is reported); a floor to beat, whatever the budget: an IEEE feeder's hold-mid-taps
# baseline (results/ieee_baselines/, the mean over all its load profiles) and highway-env's
# constant "idle" action (results/highway_baselines/, the mean over its 100 episodes).
TARGETS = {"gym:Hopper-v5": (2500.0, None), "gym:HalfCheetah-v5": (4000.0, None)}
IEEE_BASELINES = pathlib.Path("results/ieee_baselines/baselines.json")
HIGHWAY_BASELINES = pathlib.Path("results/highway_baselines/baselines.json")


def targets() -> dict:
    """env -> (target, None) for a share target, or (floor, the floor policy's name)."""
    out = dict(TARGETS)
    if IEEE_BASELINES.is_file():
        for system in json.loads(IEEE_BASELINES.read_text())["systems"].values():
            env = f"gym:{system['env_id']}"
            out[env] = (system["policies"]["hold-mid-taps"]["mean"], "hold-mid-taps")
    if HIGHWAY_BASELINES.is_file():
        for env_id, policies in json.loads(HIGHWAY_BASELINES.read_text())["results"].items():
            out[f"gym:{env_id}"] = (policies["idle"]["mean"], "idle")
    return out


def verdict(med: float, t: float, floor: str | None, seeds: int) -> str:
    """The median against its target: the share of it (a share target) or the gap to a floor."""
    if floor is None:
        return f"{med:.0f} of {t:.0f} ({100 * med / t:.0f} %, {seeds} seed(s))"
    gap = f"met by {med - t:.1f}" if med >= t else f"missed by {t - med:.1f}"
    return f"{med:.1f} vs {t:.1f}: {gap} ({seeds} seed(s))"


def recipe_of(config: dict) -> str:
    """The recipe knobs issue 27's study varies, as the run's config.json spells them."""
    search, loss, net = config.get("search", {}), config.get("loss", {}), config.get("net", {})
    parts = [search.get("root", "puct"), f"{search.get('num_simulations')} sims"]
    uniform = search.get("root_uniform_samples", 0)
    parts.append(f"{uniform} uniform root children" + (" (target corrected)" if search.get("root_uniform_correction")
                                                       else "") if uniform else "no uniform root children")
    if config.get("lr_schedule"):
        lr = config["lr_schedule"]
        parts.append(f"{lr['kind']} learning rate to {lr['final_fraction']:g}×")
    if search.get("root_mode_child"):
        parts.append("the policy's mode as first root child")
    if loss.get("temporal_weight"):
        parts.append(f"temporal consistency λ {loss['temporal_weight']:g} (width {net.get('temporal_dim')})")
    parts.append(f"{config.get('updates_per_env_step')} updates/step")
    if config.get("value_bootstrap") == "target-net":
        parts.append(f"target-net bootstrap (copied every {config.get('target_net_interval')} updates)")
    if config.get("reanalyse_steps_per_iteration"):
        parts.append(f"Reanalyse {config.get('reanalyse_targets')}")
    return ", ".join(parts)


def entropies(metrics: pathlib.Path) -> tuple:
    """The policy entropy of the first and the last logged update (the uniform-children study)."""
    seen = [json.loads(l)["loss"]["entropy"] for l in metrics.read_text().splitlines()
            if l.strip() and "loss" in json.loads(l)]
    return (seen[0], seen[-1]) if seen else (None, None)


def entropy_span(run: dict) -> str:
    """`first → last` policy entropy, or n/a where the metrics lines do not log it (a RobustZero
    run logs its losses under `robust`)."""
    first, last = run["entropy_first"], run["entropy_last"]
    return "n/a" if first is None else f"{first:.2f} → {last:.2f}"


def curve(metrics: pathlib.Path) -> list:
    points = []
    for line in metrics.read_text().splitlines():
        if not line.strip():
            continue
        d = json.loads(line)
        if "eval_return" in d:
            points.append((d["env_steps"], d["eval_return"], d["wall_s"]))
    return points


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit("usage: summarize_robots.py FOLDER PRODUCING_COMMAND")
    folder, producer = pathlib.Path(sys.argv[1]), sys.argv[2]
    runs = []
    for path in sorted(folder.glob("*_eval.json")):
        r = json.loads(path.read_text())
        name = path.name.removesuffix("_eval.json")
        pts = curve(folder / f"{name}_metrics.jsonl")
        config = json.loads((folder / f"{name}_config.json").read_text())
        first, last = entropies(folder / f"{name}_metrics.jsonl")
        runs.append({
            "recipe": recipe_of(config), "entropy_first": first, "entropy_last": last,
            "run": name, "env": r["env"], "algo": r["algo"], "episodes": r["episodes"],
            "mean": r["mean"], "std": r["std"], "env_steps": pts[-1][0] if pts else None,
            "train_wall_min": pts[-1][2] / 60 if pts else None,
            "curve": [{"env_steps": s, "eval_return": e} for s, e, _ in pts],
        })
    (folder / "summary.json").write_text(json.dumps({"producer": producer, "runs": runs}, indent=1) + "\n")
    out = [f"# Robots: S-MuZero and RobustZero on gymnasium environments (issue 27)\n",
           f"Produced by `{producer}` (figures read from the JSON files; `summary.json` holds them).",
           "Greedy evaluation: 10 episodes, seed 12345, the run's own 50 simulations.",
           "Each run's command: `CONFIG=scripts/configs/robots_<tag>.json TAG=_<tag> SEEDS=<seed> ENVS=<env>",
           "STEPS=<env steps> bash scripts/reproduce_robot_results.sh`, the tag being the part of its name between env",
           "and seed (`targetnet100k`, `targetnet50k`: `robots_targetnet.json`, STEPS=100000, 50000; `mode100k`:",
           "`robots_mode.json`, STEPS=100000; `IEEE34-v0`: ENVS=rz_voltvar:rz/IEEE34-v0).",
           "A run whose name starts with `robustzero` adds `ALGO=robustzero ALGO_ARGS=\"--adversary ppo:DIR --eps E",
           "--eps-unit U\"` (its config.json and worst_case.json say which). The untagged run was made with",
           "`robots.json` before the gymnasium default became the target-net bootstrap: `robots_search.json` reruns it.",
           "An IEEE feeder's target is its hold-mid-taps baseline (`results/ieee_baselines/`, the mean over all its load",
           "profiles; the evaluation's 10 episodes draw profiles by their reset seeds). A highway-env task's target is its",
           "constant `idle` action (`results/highway_baselines/`, 100 episodes; `slower` is the strongest constant there).\n",
           "| run | env steps | train wall (min) | natural return (mean ± std) | target | median vs target "
           "| policy entropy, first → last update |",
           "|---|---|---|---|---|---|---|"]
    # Seeds of one recipe (the run name without its seed) share a median.
    recipe = lambda r: r["run"].rsplit("_seed", 1)[0]
    by_recipe = {}
    for r in runs:
        by_recipe.setdefault(recipe(r), []).append(r["mean"])
    goals = targets()
    for r in runs:
        t, floor = goals.get(r["env"], (None, None))
        seeds = by_recipe[recipe(r)]
        med = statistics.median(seeds)
        said = "" if t is None else verdict(med, t, floor, len(seeds))
        goal = "" if t is None else (f"{t:.0f}" if floor is None else f"{t:.2f} ({floor})")
        out.append(f"| {r['run']} | {r['env_steps']} | {r['train_wall_min']:.0f} | {r['mean']:.1f} ± {r['std']:.1f} "
                   f"| {goal} | {said} | {entropy_span(r)} |")
    out.append("\nRecipes (from each run's config.json):\n")
    out.extend(f"- {r['run']}: {r['recipe']}" for r in runs)
    out.append("\nLearning curves (in-training greedy eval, 5 episodes, every 50,000 env steps):\n")
    for r in runs:
        pts, mark = [], 50000
        for p in r["curve"]:
            if p["env_steps"] >= mark or p is r["curve"][-1]:
                pts.append(p)
                mark = (p["env_steps"] // 50000 + 1) * 50000
        out.append(f"- {r['run']}: " + ", ".join(f"{p['env_steps'] // 1000}k {p['eval_return']:.0f}" for p in pts))
    print("\n".join(out))


if __name__ == "__main__":
    main()
