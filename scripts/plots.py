#!/usr/bin/env python3
"""Regenerates the plots of results folders from their committed JSON (the PNGs are not
committed, but for a few summary plots per family; results/.gitignore keeps the rest out).

    bash scripts/plots.sh [FOLDER...]     # default: every folder of results/; --missing: only absent PNGs

Per folder, wherever the files are:
  - a training run's learning_curve.png and robust_weights.png, from train_metrics.jsonl +
    train_config.json beside a report, or from <run>_metrics.jsonl + <run>_config.json
    (results/core): `rz_train plot` on a scratch copy, the very plots `rz_train train` draws
  - results/core/smuzero_<env>_curves.png: `rz_train curves` over the seeds' metrics, as
    scripts/reproduce_core_results.sh draws it
  - a report's return_vs_eps.png (its eps sweeps) and each adversary_*/learning_curve.png (the
    victim's return while the adversary trained): matplotlib redraws of what `rz_train
    robustness` and `rz_train adversary` draw (same series and labels, another plotting library)
  - a robust family's <env>_robustness.png and <env>_learning_curves.png: scripts/summarize_robust.py
Runs with the sim-bridge venv's Python (matplotlib); rz_train from $CARGO_TARGET_DIR/debug.
"""

import argparse
import json
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import rzenv  # noqa: E402

PALETTE = ["#e6194b", "#3cb44b", "#ffe119", "#0082c8", "#f58231"]  # plotters' Palette99 order


def lines(path: pathlib.Path, title: str, xlabel: str, ylabel: str, series: list) -> None:
    """rz_train's plot::lines in matplotlib: labelled lines with markers, legend lower right."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5.6), dpi=100)
    for i, (label, pts) in enumerate(series):
        pts = [(x, y) for x, y in pts if x is not None and y is not None]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", ms=3, lw=2, label=label,
                    color=PALETTE[i % len(PALETTE)])
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def wanted(path: pathlib.Path, missing: bool) -> bool:
    return not (missing and path.exists())


def report_plots(rep: pathlib.Path, missing: bool) -> list:
    made = []
    r = json.loads((rep / "report.json").read_text())
    out = rep / "return_vs_eps.png"
    if wanted(out, missing) and (r.get("sweep_uniform") or r.get("sweep_ppo")):
        pts = lambda key: [(p["eps"], p["mean"]) for p in r.get(key, [])]
        lines(out, f"{r['algo']} {r['env']} under attack (eps in raw observation units)", "eps (l_inf, raw units)",
              f"mean return over {r['episodes']} episodes",
              [("uniform noise", pts("sweep_uniform")), ("PPO adversary", pts("sweep_ppo"))])
        made.append(out)
    for adv in sorted(rep.glob("adversary_*")):
        meta, metrics, out = adv / "adversary.json", adv / "metrics.jsonl", adv / "learning_curve.png"
        if not (meta.is_file() and metrics.is_file()) or not wanted(out, missing):
            continue
        m = json.loads(meta.read_text())
        curve = [(d["env_steps"], d["victim_return"]) for d in map(json.loads, metrics.read_text().splitlines())
                 if d.get("victim_return") is not None]
        if curve:
            lines(out, f"{m['algo']} adversary vs {m['env']} victim, eps {m['eps']} (raw units)",
                  "adversary environment steps", "victim return under attack (exploring adversary)",
                  [("victim return per iteration", curve)])
            made.append(out)
    return made


def run_plot(metrics: pathlib.Path, config: pathlib.Path, dest: pathlib.Path, prefix: str, missing: bool) -> list:
    """`rz_train plot` on a scratch run folder holding METRICS and CONFIG; its PNGs to DEST/PREFIX*."""
    targets = {"learning_curve.png": dest / f"{prefix}learning_curve.png",
               "robust_weights.png": dest / f"{prefix}robust_weights.png"}
    if missing and targets["learning_curve.png"].exists():
        return []
    with tempfile.TemporaryDirectory() as tmp:
        run = pathlib.Path(tmp)
        shutil.copy(metrics, run / "metrics.jsonl")
        shutil.copy(config, run / "config.json")
        subprocess.run([str(rzenv.rz_train()), "plot", "--run", str(run)], check=True, capture_output=True)
        made = []
        for name, target in targets.items():
            if (run / name).is_file():
                shutil.copy(run / name, target)
                made.append(target)
        return made


def core_curves(folder: pathlib.Path, missing: bool) -> list:
    """smuzero_<env>_curves.png from smuzero_<env>_seed<k>_metrics.jsonl (reproduce_core_results.sh)."""
    made = []
    seeds: dict = {}
    for p in sorted(folder.glob("smuzero_*_seed*_metrics.jsonl")):
        m = re.match(r"smuzero_(\w+?)_seed(\d+)_metrics\.jsonl$", p.name)
        if m:
            seeds.setdefault(m[1], []).append(p)
    for env, files in seeds.items():
        out = folder / f"smuzero_{env}_curves.png"
        if not wanted(out, missing):
            continue
        with tempfile.TemporaryDirectory() as tmp:
            runs = []
            for f in files:
                run = pathlib.Path(tmp) / f.name.removesuffix("_metrics.jsonl")
                run.mkdir()
                shutil.copy(f, run / "metrics.jsonl")
                runs.append(str(run))
            subprocess.run([str(rzenv.rz_train()), "curves", "--out", str(out), "--title",
                            f"S-MuZero on {env} (greedy eval, 10 episodes per point)", *runs],
                           check=True, capture_output=True)
        made.append(out)
    return made


def family_plots(folder: pathlib.Path, missing: bool) -> list:
    made = []
    for report in sorted(folder.rglob("report.json")):
        rep = report.parent
        made += report_plots(rep, missing)
        if (rep / "train_metrics.jsonl").is_file() and (rep / "train_config.json").is_file():
            made += run_plot(rep / "train_metrics.jsonl", rep / "train_config.json", rep, "", missing)
    for metrics in sorted(p for p in folder.rglob("*_metrics.jsonl") if p.name != "train_metrics.jsonl"):
        stem = metrics.name.removesuffix("metrics.jsonl")
        config = metrics.with_name(stem + "config.json")
        if config.is_file():
            made += run_plot(metrics, config, metrics.parent, stem, missing)
    if folder.name == "core":
        made += core_curves(folder, missing)
    if (folder / "summary.json").is_file():
        import summarize_robust as sr

        table = sr.load(folder)
        if table:
            if not missing or not all((folder / f"{env}_robustness.png").exists() for env in table):
                sr.plot(sr.summarise(table), folder)
                made += [folder / f"{env}_robustness.png" for env in table]
            if not missing or not all((folder / f"{env}_learning_curves.png").exists() for env in table):
                sr.plot_curves(table, folder)
                made += [folder / f"{env}_learning_curves.png" for env in table]
    return made


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="*", type=pathlib.Path)
    ap.add_argument("--missing", action="store_true", help="draw only the PNGs that are not there")
    a = ap.parse_args()
    folders = a.folders or sorted(p for p in (rzenv.REPO / "results").iterdir() if p.is_dir())
    total = 0
    for folder in folders:
        made = family_plots(folder, a.missing)
        total += len(made)
        print(f"{folder}: {len(made)} PNGs")
    print(f"{total} PNGs written")


if __name__ == "__main__":
    main()
