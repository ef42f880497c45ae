#!/usr/bin/env bash
# CI suite: the results scripts (tests/scripts, stdlib unittest, about 20 s): the paper's-ordering
# verdicts summarize_robust.py writes into results/*/README.md, its medians and median agent,
# compare_runs.py's shared-prefix count; the experiment driver scripts/experiments.py against a
# stand-in rz_train (manifest expansion into the former scripts' command lines, done runs skipped,
# unfinished ones resumed, training attackers ordered before their agents, failures reported with
# their dependants unstarted); and that results/*/manifest.toml, results/index.json and
# results/README.md's answers table agree with the committed reports. Needs no venv.
set -euo pipefail
cd "$(dirname "$0")/../.."
python3 -m unittest discover -s tests/scripts -v
echo "15-results-scripts: passed"
