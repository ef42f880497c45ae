#!/usr/bin/env python3
"""Per-run in-training evaluation curves from `rz_train train` metrics files (stdlib only).

    python3 scripts/eval_curves.py A/train_metrics.jsonl [B/train_metrics.jsonl ...]

Prints, per file, `env_steps: eval_return ± eval_std` at every logged interval (a std near 500 on
Pendulum means some of the 10 episodes stayed stuck low), and, for every file after the first, how
many leading metrics lines equal the first file's apart from wall_s (e.g. a 100k-step run against
the 50k run of the same seed).
"""

import json
import sys


def lines(path: str) -> list:
    with open(path) as f:
        return [json.loads(l) for l in f if l.strip()]


def same_prefix(a: list, b: list) -> int:
    """Leading lines of a and b that are equal once wall_s is dropped."""
    n = 0
    for x, y in zip(a, b):
        if {k: v for k, v in x.items() if k != "wall_s"} != {k: v for k, v in y.items() if k != "wall_s"}:
            break
        n += 1
    return n


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    runs = [(p, lines(p)) for p in sys.argv[1:]]
    for path, rows in runs:
        curve = [f"{r['env_steps'] // 1000}k {r['eval_return']:.1f}±{r['eval_std']:.1f}"
                 for r in rows if r.get("eval_return") is not None]
        print(f"{path}: " + "  ".join(curve))
    first_path, first = runs[0]
    for path, rows in runs[1:]:
        n = same_prefix(first, rows)
        upto = f" (up to env step {first[n - 1]['env_steps']})" if n else ""
        print(f"{path}: {n} leading lines equal {first_path}'s apart from wall_s{upto}")


if __name__ == "__main__":
    main()
