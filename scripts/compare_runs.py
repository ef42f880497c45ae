#!/usr/bin/env python3
"""Seconds per log interval of one or more runs' metrics.jsonl, side by side, as markdown.

    python3 scripts/compare_runs.py [--std] A/metrics.jsonl [B/metrics.jsonl ...]

Columns: env steps and learner updates of each interval (from the first file), then per file
the interval's seconds and its greedy eval return; then each run's total minutes. With two
files, the last line says whether every metrics line is identical apart from wall_s (losses,
evaluations, entropy): what BENCHMARKS.md uses to check that flushing subnormals changed no
result. When they are not, it says how many leading lines agree and at which env step the first
difference is (a run stopped early is compared over the lines it has). Labels are the file names without `_metrics.jsonl` (the run folder's name for a
plain metrics.jsonl or a report's train_metrics.jsonl), or NAME=PATH to set one. `--std` adds
each eval's std over its episodes (on Pendulum a std near 500 means some of the 10 in-training
episodes stayed stuck low).
"""
import json
import pathlib
import sys


def load(arg):
    label, _, path = arg.rpartition("=")
    path = pathlib.Path(path)
    lines = [json.loads(l) for l in path.read_text().splitlines() if l.strip()]
    stem = path.stem.removesuffix("_metrics")
    return label or (path.parent.name if stem in ("metrics", "train") else stem), lines


def same_prefix(a: list, b: list) -> int:
    """Leading metrics lines of a and b that are equal once the clock (wall_s, timing) is dropped."""
    a, b = ([{k: v for k, v in d.items() if k not in ("wall_s", "timing")} for d in lines] for lines in (a, b))
    return next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))


def main(args):
    std = "--std" in args
    args = [a for a in args if a != "--std"]
    if not args:
        sys.exit(__doc__)
    runs = [load(a) for a in args]
    heads = "".join(f" s, {n} | eval, {n} |" for n, _ in runs)
    print(f"| env steps | updates in interval |{heads}")
    print("|---|---|" + "---|---|" * len(runs))
    prev = [0.0] * len(runs)
    prev_updates = 0
    first = runs[0][1]
    for i, line in enumerate(first):
        cells = []
        for j, (_, lines) in enumerate(runs):
            if i < len(lines):
                d = lines[i]
                spread = f" ± {d['eval_std']:.1f}" if std else ""
                cells.append(f" {d['wall_s'] - prev[j]:.0f} | {d['eval_return']:.1f}{spread} |")
                prev[j] = d["wall_s"]
            else:
                cells.append(" | |")
        print(f"| {line['env_steps']} | {line['updates'] - prev_updates} |{''.join(cells)}")
        prev_updates = line["updates"]
    print()
    totals = [(n, lines[-1]["wall_s"] / 60) for n, lines in runs]
    ratio = f" ({totals[0][1] / totals[1][1]:.1f}x)" if len(runs) == 2 else ""
    print("Total: " + ", ".join(f"{n} {m:.1f} min" for n, m in totals) + ratio + ".")
    if len(runs) == 2:
        a, b = (lines for _, lines in runs)
        same = same_prefix(a, b)
        identical = same == len(a) == len(b)
        detail = ""
        if not identical:
            detail = f" (the first {same} of {len(a)} / {len(b)} lines agree"
            detail += f"; first difference at {a[same]['env_steps']} env steps)" if same < min(len(a), len(b)) else ")"
        print(f"Every metrics line identical apart from wall_s (losses, evals, entropy): {identical}{detail}.")


if __name__ == "__main__":
    main(sys.argv[1:])
