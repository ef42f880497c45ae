#!/usr/bin/env python3
"""Prints a markdown table of every *_eval.json in a results folder (stdlib only).

Arguments: the folder, then the command that produced it (named in the header).
"""

import json
import pathlib
import sys


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit("usage: summarize_evals.py FOLDER PRODUCING_COMMAND")
    folder, producer = pathlib.Path(sys.argv[1]), sys.argv[2]
    rows = []
    for path in sorted(folder.glob("*_eval.json")):
        r = json.loads(path.read_text())
        metrics = path.with_name(path.name.replace("_eval.json", "_metrics.jsonl"))
        wall = ""
        if metrics.exists():
            lines = [json.loads(l) for l in metrics.read_text().splitlines() if l.strip()]
            if lines:
                wall = f"{lines[-1]['wall_s'] / 60:.1f}"
        rows.append((r["env"], r["algo"], path.name, r["attack"], r["eps"], r["episodes"], r["mean"], r["std"], wall))
    print(f"# Results in {folder}\n")
    print(f"Produced by `{producer}`; figures are read from the JSON files.\n")
    print("| env | algo | run | attack | eps | episodes | mean ± std | train wall (min) |")
    print("|---|---|---|---|---|---|---|---|")
    for env, algo, name, attack, eps, n, mean, std, wall in rows:
        print(f"| {env} | {algo} | {name.replace('_eval.json', '')} | {attack} | {eps} | {n} | {mean:.1f} ± {std:.1f} | {wall} |")


if __name__ == "__main__":
    main()
