#!/usr/bin/env python3
"""Summarises the `rz_train robustness` reports of a robust family, e.g. results/robust/ (issue 4);
scripts/experiments.py runs it after the family's runs.

Reads OUT/<variant>_<env>_seed<k>/report.json, writes OUT/summary.json, OUT/README.md (median
over seeds with the min–max spread, the median agent, the per-seed table, the paper's ordering
check, the in-training learning curves), OUT/<env>_robustness.png and OUT/<env>_learning_curves.png.
Every figure comes from the JSON reports and metrics files; nothing is typed in.
Run with a Python that has matplotlib (the sim-bridge venv has it).
"""

import json
import pathlib
import re
import statistics
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import reports  # noqa: E402

SCENARIOS = ["natural", "worst-case", "random", "unseen: gaussian", "unseen: ddpg", "unseen: mad"]
ORDER = ["robustzero", "smuzero", "smuzero-worst", "smuzero-random", "robustzero-refresh",
         "smuzero-worst-refresh", "robustzero-cl", "robustzero-w1", "robustzero-w2", "robustzero-only-wc",
         "robustzero-only-rc"]
# Name suffix of agents trained against a refreshing attacker (TRAIN_CONFIG=scripts/configs/robust_refresh.json).
REFRESH = "-refresh"
BASELINES = ["smuzero", "smuzero-worst", "smuzero-random"]
NAME = re.compile(r"^(?P<variant>.+)_(?P<env>cartpole|pendulum)_seed(?P<seed>\d+)$")


def load(out: pathlib.Path) -> dict:
    """{env: {variant: {seed: {scenario: (mean, std)}}}} plus the budgets seen."""
    table: dict = {}
    for path in sorted(out.glob("*/report.json")):
        m = NAME.match(path.parent.name)
        if not m:
            continue
        r = json.loads(path.read_text())
        rows = {x["scenario"]: (x["mean"], x["std"]) for x in reports.legacy_rows(r)}
        rows["_steps"] = r["agent_env_steps"]
        rows["_eps"] = reports.headline_eps(r)
        rows["_episodes"] = r["episodes"]
        rows["_sweep"] = {kind: {pt["eps"]: pt["mean"] for pt in r.get(f"sweep_{kind}", [])}
                          for kind in ("uniform", "ppo")}
        # The training run's metrics lines and config, copied beside the report by the script.
        metrics, config = path.parent / "train_metrics.jsonl", path.parent / "train_config.json"
        rows["_metrics"] = ([json.loads(l) for l in metrics.read_text().splitlines() if l.strip()]
                            if metrics.exists() else [])
        rows["_config"] = json.loads(config.read_text()) if config.exists() else None
        table.setdefault(m["env"], {}).setdefault(m["variant"], {})[int(m["seed"])] = rows
    return table


def ordered(variants) -> list:
    """Variant names in the tables' order: ORDER first, any others after, alphabetically."""
    return [v for v in ORDER if v in variants] + sorted(v for v in variants if v not in ORDER)


def median_agent(seeds: dict) -> int:
    """The seed whose worst-case return is the median (lower median for an even count)."""
    ranked = sorted(seeds, key=lambda s: (seeds[s]["worst-case"][0], s))
    return ranked[(len(ranked) - 1) // 2]


def spread(vals: list, seeds: list) -> dict:
    """Median, min and max of one scenario's per-seed means, with the seeds they come from."""
    return {"median": statistics.median(vals), "min": min(vals), "max": max(vals),
            "per_seed": vals, "seeds": seeds}


def on_seeds(cell: dict, keep: set) -> dict:
    """spread() of one scenario's cell restricted to the seeds in keep."""
    pairs = [(v, s) for v, s in zip(cell["per_seed"], cell["seeds"]) if s in keep]
    return spread([v for v, _ in pairs], [s for _, s in pairs])


def summarise(table: dict) -> dict:
    summary: dict = {}
    for env, variants in table.items():
        for variant, seeds in variants.items():
            cell = {"seeds": sorted(seeds), "median_agent_seed": median_agent(seeds),
                    "env_steps": sorted({v["_steps"] for v in seeds.values()}),
                    "eps": sorted({v["_eps"] for v in seeds.values()}),
                    "episodes": sorted({v["_episodes"] for v in seeds.values()})}
            for sc in SCENARIOS:
                have = [s for s in sorted(seeds) if sc in seeds[s]]
                if have:
                    cell[sc] = spread([seeds[s][sc][0] for s in have], have)
            cell["sweep"] = {}
            for kind in ("uniform", "ppo"):
                points = sorted({e for s in seeds.values() for e in s["_sweep"][kind]})
                cell["sweep"][kind] = {
                    str(e): statistics.median([s["_sweep"][kind][e] for s in seeds.values()
                                               if e in s["_sweep"][kind]]) for e in points}
            summary.setdefault(env, {})[variant] = cell
    return summary


ATTACKED = ["worst-case", "random"]


def ordering_line(cells: dict, rz_name: str, label: str, baselines: list, sc: str) -> str | None:
    """One scenario's verdict for one robust agent: its median above every baseline's median, and
    the stricter reading by seed (its worst seed above every baseline's best seed). With a
    baseline not run, a pass only holds among those run; where the agents' seed sets differ, both
    readings use only the seeds they all have, and the line names them."""
    rz = cells[rz_name].get(sc)
    others = {b: cells[b][sc] for b in baselines if b in cells and sc in cells[b]}
    if rz is None or not others:
        return None
    missing = [b for b in baselines if b not in others]
    among = " among those run" if missing else ""
    # Medians over different seed sets are not comparable draws: where the agents do not all have
    # the same seeds, the verdict is taken on the seeds every one of them has.
    common = set(rz["seeds"]).intersection(*(o["seeds"] for o in others.values()))
    matched = ""
    if any(set(c["seeds"]) != common for c in [rz, *others.values()]):
        if not common:
            return f"- {sc}: {label}: no seed that it and the baselines all have, undecided"
        rz, others = on_seeds(rz, common), {b: on_seeds(o, common) for b, o in others.items()}
        matched = f" (on seeds {', '.join(map(str, sorted(common)))}: the ones they all have)"
    verdict = "NO"
    if all(rz["median"] > o["median"] for o in others.values()):
        verdict = f"yes{among}" + (f", undecided ({', '.join(missing)} not run)" if missing else "")
    by_seed = f"yes{among}" if all(rz["min"] > o["max"] for o in others.values()) else "no"
    best = max(o["max"] for o in others.values())
    detail = ", ".join(f"{b} {o['median']:.1f}" for b, o in others.items())
    return (f"- {sc}{matched}: {label} {rz['median']:.1f} vs {detail} → above every S-MuZero variant: "
            f"**{verdict}**; by seed, its worst {rz['min']:.1f} above the baselines' best {best:.1f}: "
            f"{by_seed}")


def ordering(cells: dict) -> list[str]:
    """The paper's claim per attacked scenario: RobustZero's median above every S-MuZero variant's.
    A RobustZero trained against a refreshing attacker (robustzero-refresh) is checked the same
    way, against the fixed-attacker baselines and S-MuZero-worst with the same refresh. The
    ablations are then held to the same test, to show which parts of RobustZero carry the claim."""
    if "robustzero" not in cells:
        return ["RobustZero has no report yet."]
    # (agent, label, baselines); the refreshing RobustZero is also held against S-MuZero-worst
    # trained the same way.
    claim = [("robustzero", "RobustZero", BASELINES),
             ("robustzero" + REFRESH, "RobustZero-refresh", BASELINES + ["smuzero-worst" + REFRESH])]
    ablations = [(v, v, BASELINES) for v in ordered(cells)
                 if v.startswith("robustzero-") and not v.endswith(REFRESH)]

    def check(agents: list) -> list[str]:
        found = (ordering_line(cells, name, label, bases, sc)
                 for name, label, bases in agents if name in cells for sc in ATTACKED)
        return [line for line in found if line]

    lines = check(claim)
    if ablations:
        lines.append("\nThe ablations held to the same test (not the paper's claim, which is about the full "
                     "method; they show which parts carry it):\n")
        lines.extend(check(ablations))
    return lines


def sweep_table(cells: dict, names: list[str]) -> list[str]:
    """Median over seeds of the eps-sweep points: uniform noise, and the PPO adversary trained at
    the report's eps with its output rescaled to each eps (not retrained per eps)."""
    lines = ["### eps sweep (median over seeds)\n",
             "PPO columns reuse the adversary trained against that agent at the report's eps, its "
             "output rescaled to each eps (delta = eps * tanh(mu)); it is not retrained per eps.\n"]
    for kind, label in (("ppo", "PPO adversary"), ("uniform", "uniform noise")):
        points = sorted({float(e) for v in names for e in cells[v].get("sweep", {}).get(kind, {})})
        if not points:
            continue
        lines.append(f"| {label} | " + " | ".join(f"eps {e:g}" for e in points) + " |")
        lines.append("|---|" + "---|" * len(points))
        for v in names:
            sw = cells[v].get("sweep", {}).get(kind, {})
            vals = [f"{sw[str(e)]:.1f}" if str(e) in sw else "n/a" for e in points]
            lines.append(f"| {v} | " + " | ".join(vals) + " |")
        lines.append("")
    return lines


def reference_lines(env: str, out_dir: pathlib.Path) -> list[str]:
    """Reference episode lengths (scripts/cartpole_reference_returns.py) to read worst cases by."""
    path = out_dir / f"{env}_reference_returns.json"
    if not path.exists():
        return []
    ref = json.loads(path.read_text())
    return ["", f"Reference points ({ref['constant_action']['episodes']} gymnasium episodes each, "
            f"`scripts/cartpole_reference_returns.py`): a constant action lasts "
            f"{ref['constant_action']['mean']:.1f} steps, always pushing away from the side the pole "
            f"leans to {ref['anti_policy']['mean']:.1f}, a uniformly random policy "
            f"{ref['random_policy']['mean']:.1f}. The pole terminates at "
            f"{ref['termination_angle_rad']:.4f} rad, so an l_inf budget near that can make an upright "
            "pole's observed angle point either way."]


WEIGHTS = [("w1", "w1"), ("w2", "w2"), ("ctr_wc", "L̃_ctr (D_WC)"), ("ctr_rc", "L̂_ctr (D_RC)")]
# Figures a one-buffer ablation has no use for. Runs since commit f2624c2 log them as null; the
# older seed-0 runs logged a 0 or an unused w1, which this masks.
NOT_APPLICABLE = {"robustzero-only-wc": {"w1", "ctr_rc"}, "robustzero-only-rc": {"w1", "ctr_wc"}}


def final_weights(variant: str, seeds: dict) -> dict:
    """{key: [value at the last metric line of each seed's training]} from train_metrics.jsonl."""
    found: dict = {}
    for rows in seeds.values():
        robust = next((l["robust"] for l in reversed(rows["_metrics"]) if l.get("robust")), {})
        for key, _ in WEIGHTS:
            if robust.get(key) is not None and key not in NOT_APPLICABLE.get(variant, set()):
                found.setdefault(key, []).append(robust[key])
    return found


def weights_table(names: list, variants: dict) -> list[str]:
    """The adaptive weights and consistency losses the agents ended training with."""
    rows = []
    for v in names:
        w = final_weights(v, variants[v])
        if w:
            cells = [f"{statistics.median(w[k]):.3g} [{min(w[k]):.3g} – {max(w[k]):.3g}]" if k in w else "n/a"
                     for k, _ in WEIGHTS]
            rows.append(f"| {v} | " + " | ".join(cells) + " |")
    if not rows:
        return []
    return ["At the end of training (last metrics line of each seed's `train_metrics.jsonl`; median "
            "[min – max] over seeds). An ablation whose weight barely differs from RobustZero's "
            "(w1 = 1 against an adaptive w1 near 1) changes the run's random stream more than its "
            "objective, so its difference from RobustZero is seed-to-seed spread.\n",
            "| variant | " + " | ".join(label for _, label in WEIGHTS) + " |",
            "|---|" + "---|" * len(WEIGHTS)] + rows + [""]


def streams(config: dict | None) -> str:
    """Which collectors fed the run, from its saved train_config.json: the budget is split evenly
    over the streams, so a two-buffer run collects half its steps under uniform noise."""
    if config is None:
        return "?"
    ablation = (config.get("robust") or {}).get("ablation")
    return {"smuzero": "clean", "smuzero-worst": "D_WC", "smuzero-random": "D_RC"}.get(
        config["algo"], {"only-wc": "D_WC", "only-rc": "D_RC"}.get(ablation, "D_WC + D_RC (half each)"))


def curves(seeds: dict) -> dict:
    """{env_steps: [in-training eval return of each seed]}: the greedy evaluation on clean
    observations that `rz_train train` logs every interval."""
    found: dict = {}
    for rows in seeds.values():
        for line in rows["_metrics"]:
            if line.get("eval_return") is not None:
                found.setdefault(line["env_steps"], []).append(line["eval_return"])
    return found


def curve_table(env: str, names: list, variants: dict) -> list[str]:
    """Median over seeds of the in-training clean evaluation at each logged env step."""
    per = {v: curves(variants[v]) for v in names}
    points = sorted({e for c in per.values() for e in c})
    if not points:
        return []
    logged = sorted({l["eval_episodes"] for seeds in variants.values() for rows in seeds.values()
                     for l in rows["_metrics"] if l.get("eval_episodes") is not None})
    lines = ["### Learning curves: in-training greedy eval on clean observations (median over seeds)\n",
             f"Logged by `rz_train train` every interval ({' / '.join(map(str, logged))} episodes; the "
             "natural column above is fresh episodes of the final agent). Every agent has the same "
             "total env-step budget; a two-buffer agent collects half of it under the attacker and "
             "half under uniform noise.\n",
             "| variant | collected into | " + " | ".join(f"{e // 1000}k" for e in points) + " |",
             "|---|---|" + "---|" * len(points)]
    for v in names:
        vals = [f"{statistics.median(per[v][e]):.1f}" if e in per[v] else "n/a" for e in points]
        where = sorted({streams(rows["_config"]) for rows in variants[v].values()})
        lines.append(f"| {v} | {', '.join(where)} | " + " | ".join(vals) + " |")
    return lines + ["", f"![{env} learning curves]({env}_learning_curves.png)\n"]


def markdown(table: dict, summary: dict, out_dir: pathlib.Path) -> str:
    manifest = out_dir / "manifest.toml"
    made = (f"Made by `python3 scripts/experiments.py run {out_dir.as_posix()}/manifest.toml` (its runs, judges "
            "and this page); plots of single runs: `bash scripts/plots.sh`.\n" if manifest.exists() else "")
    out = ["# RobustZero vs S-MuZero variants (generated by scripts/summarize_robust.py)\n"] + ([made] if made else [])
    out += ["Each cell: median over seeds of the per-agent mean return (50 evaluation episodes unless "
           "stated), [min – max] over seeds. Worst case = a PPO adversary trained against that very "
           "agent; random = uniform noise in the l_inf ball; gaussian, DDPG and mad were never seen in "
           "training (mad is white-box). eps in raw observation units.\n"]
    about = out_dir / "ABOUT.md"  # a hand-written note on what the folder holds (no figures)
    if about.exists():
        out.append(about.read_text().strip() + "\n")
    for env in sorted(summary):
        cells = summary[env]
        names = ordered(cells)
        any_cell = next(iter(cells.values()))
        out.append(f"## {env} (eps {any_cell['eps']}, env-step budget {any_cell['env_steps']})\n")
        out.append("| variant | seeds | median agent | " + " | ".join(SCENARIOS) + " |")
        out.append("|---|---|---|" + "---|" * len(SCENARIOS))
        for v in names:
            c = cells[v]
            vals = [f"{c[sc]['median']:.1f} [{c[sc]['min']:.1f} – {c[sc]['max']:.1f}]" if sc in c else "n/a"
                    for sc in SCENARIOS]
            out.append(f"| {v} | {len(c['seeds'])} | seed {c['median_agent_seed']} | " + " | ".join(vals) + " |")
        out.append("\nThe paper's ordering (RobustZero's worst- and random-case above every S-MuZero variant):\n")
        out.extend(ordering(cells))
        out.extend(reference_lines(env, out_dir))
        out.append(f"\n![{env}]({env}_robustness.png)\n")
        out.extend(sweep_table(cells, names))
        out.extend(weights_table(names, table[env]))
        out.extend(curve_table(env, names, table[env]))
        failures = out_dir / f"{env}_failures.md"  # scripts/pendulum_failures.py: how episodes end
        if failures.exists():
            out.append(f"How each agent's natural episodes end (upright, stuck low, spinning): "
                       f"[{failures.name}]({failures.name}).\n")
        out.append("<details><summary>Per seed (mean ± std over episodes)</summary>\n")
        out.append("| variant | seed | " + " | ".join(SCENARIOS) + " |")
        out.append("|---|---|" + "---|" * len(SCENARIOS))
        for v in names:
            for s, rows in sorted(table[env][v].items()):
                vals = [f"{rows[sc][0]:.1f} ± {rows[sc][1]:.1f}" if sc in rows else "n/a" for sc in SCENARIOS]
                out.append(f"| {v} | {s} | " + " | ".join(vals) + " |")
        out.append("\n</details>\n")
    return "\n".join(out)


def plot(summary: dict, out: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = ["natural", "worst-case", "random", "unseen: gaussian", "unseen: ddpg"]
    for env, cells in summary.items():
        names = ordered(cells)
        fig, ax = plt.subplots(figsize=(max(8, 1.3 * len(names)), 4.5))
        width = 0.8 / len(shown)
        for i, sc in enumerate(shown):
            xs, med, lo, hi = [], [], [], []
            for j, v in enumerate(names):
                if sc in cells[v]:
                    c = cells[v][sc]
                    xs.append(j + (i - len(shown) / 2 + 0.5) * width)
                    med.append(c["median"])
                    lo.append(c["median"] - c["min"])
                    hi.append(c["max"] - c["median"])
            ax.bar(xs, med, width, yerr=[lo, hi], capsize=2, label=sc)
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels(names, rotation=25, ha="right")
        ax.set_ylabel("return (median over seeds, bars: min–max)")
        ax.set_title(f"{env}: returns under attack")
        ax.legend(fontsize=8, ncol=len(shown))
        fig.tight_layout()
        fig.savefig(out / f"{env}_robustness.png", dpi=110)
        plt.close(fig)


def plot_curves(table: dict, out: pathlib.Path) -> None:
    """OUT/<env>_learning_curves.png: median over seeds of the in-training clean eval, min–max band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for env, variants in table.items():
        names = ordered(variants)
        per = {v: curves(variants[v]) for v in names}
        if not any(per.values()):
            continue
        fig, ax = plt.subplots(figsize=(9, 5))
        for v in names:
            xs = sorted(per[v])
            if not xs:
                continue
            med = [statistics.median(per[v][x]) for x in xs]
            line, = ax.plot(xs, med, label=f"{v} ({len(variants[v])} seeds)",
                            ls="-" if v in ORDER[:4] else "--")
            ax.fill_between(xs, [min(per[v][x]) for x in xs], [max(per[v][x]) for x in xs],
                            color=line.get_color(), alpha=0.08)
        ax.set_xlabel("env steps (all collectors together)")
        ax.set_ylabel("in-training eval return, clean obs (median, band: min–max)")
        ax.set_title(f"{env}: learning curves at equal env-step budget")
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        fig.savefig(out / f"{env}_learning_curves.png", dpi=110)
        plt.close(fig)


def main() -> None:
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/robust")
    table = load(out)
    if not table:
        sys.exit(f"no reports under {out}")
    summary = summarise(table)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "README.md").write_text(markdown(table, summary, out) + "\n")
    plot(summary, out)
    plot_curves(table, out)
    print((out / "README.md").read_text())


if __name__ == "__main__":
    main()
