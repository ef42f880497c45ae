#!/usr/bin/env bash
# CI suite: the results scripts' arithmetic (tests/scripts, stdlib unittest, under a second):
# the paper's-ordering verdicts summarize_robust.py writes into results/*/README.md, its medians
# and median agent, compare_runs.py's shared-prefix count, and which steps
# reproduce_robust_results.sh runs per VARIANTS, and the agents reproduce_budget_check.sh starts
# (against a stand-in rz_train). Needs no venv.
set -euo pipefail
cd "$(dirname "$0")/../.."
python3 -m unittest discover -s tests/scripts -v
echo "15-results-scripts: passed"
