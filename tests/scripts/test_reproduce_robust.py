"""Which steps scripts/reproduce_robust_results.sh runs for a given VARIANTS, and which agents
scripts/reproduce_budget_check.sh starts (stdlib only): the scripts are run against a stand-in
rz_train that records its calls and writes the files the scripts check for, so nothing is trained. Run: python3 -m unittest discover tests/scripts
"""

import json
import os
import pathlib
import shutil
import subprocess
import tempfile
import unittest

ROOT = pathlib.Path(__file__).resolve().parents[2]

# A stand-in for rz_train: logs "<command> <--out>" and writes what the script looks for.
FAKE_RZ_TRAIN = r"""#!/usr/bin/env bash
cmd="$1"; shift; out=""; steps=""; ckpt=""; eps=""; adv_steps=""; adv_seed=""
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="$2"; shift ;; --env-steps) steps="$2"; shift ;; --checkpoint) ckpt="$2"; shift ;;
    --eps) eps="$2"; shift ;; --adv-steps) adv_steps="$2"; shift ;; --adv-seed) adv_seed="$2"; shift ;;
  esac; shift
done
echo "$cmd $(basename "$out")" >> "$CALLS"
[ -z "${STEPS_LOG:-}" ] || echo "$cmd $(basename "$out") $steps" >> "$STEPS_LOG"
[ "$(basename "$out")" != "${FAIL_OUT:-}" ] || exit 3
[ "$(basename "$out")" != "${SLOW_OUT:-}" ] || sleep 2
mkdir -p "$out"
case "$cmd" in
  train) mkdir -p "$out/checkpoint"; echo "{\"env_steps\": $steps}" > "$out/checkpoint/state.json"
         echo '{}' > "$out/metrics.jsonl"; echo '{}' > "$out/config.json" ;;
  adversary) echo '{}' > "$out/adversary.json"; : > "$out/actor.bpk" ;;
  robustness) echo '{}' > "$out/report.json"
    # Its PPO judge, as the real command saves it (NO_JUDGES: a judge that was never saved).
    [ -n "${NO_JUDGES:-}" ] && exit 0
    name="$(basename "$ckpt")"; env="${name#*_}"; env="${env%_seed*}"
    victim_steps="$(grep -oE '[0-9]+' "$ckpt/checkpoint/state.json")"
    mkdir -p "$out/adversary_ppo"; : > "$out/adversary_ppo/actor.bpk"
    printf '{"algo": "ppo", "env": "%s", "seed": %s, "eps": %s, "env_steps": %s, "victim": "%s",
      "victim_env_steps": %s, "config": {"ppo": {"num_envs": 8, "rollout_steps": 256}}}' \
      "$env" "$adv_seed" "$eps" "$adv_steps" "$ckpt" "$victim_steps" > "$out/adversary_ppo/adversary.json" ;;
esac
"""


class StandInTest(unittest.TestCase):
    """A temporary folder with the stand-in rz_train, and stand-in PPO judges."""

    def setUp(self) -> None:
        self.tmp = pathlib.Path(tempfile.mkdtemp())
        fake = self.tmp / "target" / "debug" / "rz_train"
        fake.parent.mkdir(parents=True)
        fake.write_text(FAKE_RZ_TRAIN)
        fake.chmod(0o755)
        self.addCleanup(shutil.rmtree, self.tmp)

    def judge(self, seed: int = 0) -> pathlib.Path:
        """A stand-in S-MuZero PPO judge for pendulum seed SEED that the scripts may reuse; returns
        the folder to pass as ATTACKER_OUT."""
        judged = self.tmp / "judged" / f"smuzero_pendulum_seed{seed}" / "adversary_ppo"
        judged.mkdir(parents=True)
        (judged / "actor.bpk").write_bytes(b"")
        (judged / "adversary.json").write_text(json.dumps({
            "algo": "ppo", "env": "pendulum", "seed": seed, "eps": 0.2, "env_steps": 80000,
            "victim": f"runs/robust/smuzero_pendulum_seed{seed}", "victim_env_steps": 50000,
            "config": {"ppo": {"num_envs": 8, "rollout_steps": 256}}}))
        return self.tmp / "judged"


class StepSelectionTest(StandInTest):
    def calls(self, variants: str, **extra: str) -> list:
        """Runs the script for pendulum seed 0 and returns the stand-in's calls in order."""
        calls = self.tmp / "calls.log"
        calls.unlink(missing_ok=True)
        env = dict(os.environ, CARGO_TARGET_DIR=str(self.tmp / "target"), CALLS=str(calls),
                   SKIP_BUILD="1", NO_SUMMARY="1", ENVS="pendulum", SEEDS="0",
                   RUNS=str(self.tmp / "runs"), OUT=str(self.tmp / "out"),
                   CORE_RUNS=str(self.tmp / "none"), VARIANTS=variants, **extra)
        subprocess.run(["bash", str(ROOT / "scripts/reproduce_robust_results.sh")], env=env,
                       check=True, capture_output=True)
        return calls.read_text().split("\n")[:-1] if calls.exists() else []

    def report(self, name: str) -> None:
        """A committed report for pendulum seed 0 (a fresh clone: the report, no run folder)."""
        rep = self.tmp / "out" / f"{name}_pendulum_seed0"
        rep.mkdir(parents=True)
        (rep / "report.json").write_text("{}")

    def test_smuzero_alone_trains_no_attacker(self) -> None:
        self.assertEqual(self.calls("smuzero", STEPS="100000"),
                         ["train smuzero_pendulum_seed0", "robustness smuzero_pendulum_seed0"])

    def test_smuzero_random_needs_neither_smuzero_nor_attacker(self) -> None:
        self.assertEqual(self.calls("smuzero-random"),
                         ["train smuzero-random_pendulum_seed0",
                          "robustness smuzero-random_pendulum_seed0"])

    def test_attacked_agent_trains_smuzero_then_attacker(self) -> None:
        self.assertEqual(self.calls("smuzero-worst"),
                         ["train smuzero_pendulum_seed0", "adversary attacker_pendulum_seed0_eps0.2",
                          "train smuzero-worst_pendulum_seed0",
                          "robustness smuzero-worst_pendulum_seed0"])

    def test_attacked_agent_reuses_smuzeros_ppo_judge(self) -> None:
        self.assertEqual(self.calls("robustzero/cl", ATTACKER_OUT=str(self.judge())),
                         ["train robustzero-cl_pendulum_seed0",
                          "robustness robustzero-cl_pendulum_seed0"])
        self.assertTrue((self.tmp / "runs/attacker_pendulum_seed0_eps0.2/adversary.json").is_file())

    def test_check_attacker_says_whether_one_would_be_trained_and_does_nothing(self) -> None:
        judged = str(self.judge())
        for extra, expected in (({"ATTACKER_OUT": judged}, 0), ({"ATTACKER_OUT": judged, "PENDULUM_EPS": "0.1"}, 1),
                                ({}, 1)):
            env = dict(os.environ, CARGO_TARGET_DIR=str(self.tmp / "target"), CALLS=str(self.tmp / "calls.log"),
                       ENVS="pendulum", SEEDS="0", RUNS=str(self.tmp / "runs"), OUT=str(self.tmp / "out"),
                       CHECK_ATTACKER="1", **extra)
            done = subprocess.run(["bash", str(ROOT / "scripts/reproduce_robust_results.sh")], env=env,
                                  capture_output=True)
            self.assertEqual(done.returncode, expected, extra)
        self.assertFalse((self.tmp / "calls.log").exists())
        self.assertFalse((self.tmp / "runs").exists())

    def test_kept_reports_train_nothing_even_without_their_runs(self) -> None:
        for name in ("smuzero", "robustzero-cl", "smuzero-worst"):
            self.report(name)
        self.assertEqual(self.calls("smuzero robustzero/cl smuzero-worst"), [])

    def test_only_the_unreported_agent_trains_and_it_alone_needs_the_attacker(self) -> None:
        self.report("robustzero")
        self.assertEqual(self.calls("robustzero smuzero-random"),
                         ["train smuzero-random_pendulum_seed0",
                          "robustness smuzero-random_pendulum_seed0"])
        self.assertEqual(list((self.tmp / "runs").glob("attacker_*")), [])

    def test_force_redoes_a_kept_report(self) -> None:
        self.report("smuzero-random")
        self.assertEqual(self.calls("smuzero-random", FORCE="1"),
                         ["train smuzero-random_pendulum_seed0",
                          "robustness smuzero-random_pendulum_seed0"])

    def test_reuse_replaces_a_stale_attacker_folder_and_leaves_no_copy_aside(self) -> None:
        stale = self.tmp / "runs/attacker_pendulum_seed0_eps0.2"
        stale.mkdir(parents=True)
        (stale / "actor.bpk").write_bytes(b"half")  # an interrupted run's leftovers, no adversary.json
        self.calls("smuzero-worst", ATTACKER_OUT=str(self.judge()))
        self.assertTrue((stale / "adversary.json").is_file())
        self.assertEqual((stale / "actor.bpk").read_bytes(), b"")
        self.assertEqual(sorted(p.name for p in (self.tmp / "runs").glob("attacker_*")), [stale.name])


class BudgetCheckTest(StandInTest):
    def budget_check(self, **extra: str) -> subprocess.CompletedProcess:
        """Runs reproduce_budget_check.sh (pendulum seeds 0 and 1 unless EXTRA says), agents only."""
        env = dict(os.environ, CARGO_TARGET_DIR=str(self.tmp / "target"),
                   CALLS=str(self.tmp / "calls.log"), STEPS_LOG=str(self.tmp / "steps.log"),
                   SKIP_BUILD="1", NO_SUMMARY="1", ENV="pendulum", SEEDS="0 1",
                   RUNS=str(self.tmp / "runs"), OUT=str(self.tmp / "out"),
                   MORE_SEEDS_OUT=str(self.tmp / "more"), ATTACKER_RUNS=str(self.tmp / "runs50k"))
        env.update(extra)
        return subprocess.run(["bash", str(ROOT / "scripts/reproduce_budget_check.sh")], env=env,
                              capture_output=True, text=True)

    def test_each_agent_gets_the_budget_and_only_smuzero_retrains(self) -> None:
        self.judge(0)
        done = self.budget_check(ATTACKER_OUT=str(self.judge(1)), BUDGET="60000", JOBS="2")
        self.assertEqual(done.returncode, 0, done.stderr)
        trains = sorted(l for l in (self.tmp / "steps.log").read_text().splitlines()
                        if l.startswith(("train", "adversary")))
        self.assertEqual(trains, sorted(f"train {v}_pendulum_seed{s} 60000" for s in (0, 1) for v in
                                        ("robustzero", "smuzero", "smuzero-random", "smuzero-worst")))
        reports = sorted(p.parent.name for p in (self.tmp / "out").glob("*/report.json"))
        self.assertEqual(len(reports), 8)

    def test_a_failed_agent_fails_the_run_by_name(self) -> None:
        done = self.budget_check(ATTACKER_OUT=str(self.judge()), SEEDS="0",
                                 FAIL_OUT="smuzero-random_pendulum_seed0")
        self.assertEqual(done.returncode, 1)
        self.assertIn("failed: smuzero-random_pendulum_seed0", done.stderr)

    def test_a_seed_without_a_training_attacker_gets_it_made_first_in_more_seeds_out(self) -> None:
        # Seed 1 has none; slots to spare and a slow S-MuZero, so that nothing but waiting for it
        # keeps its attacked agents from starting too soon.
        done = self.budget_check(ATTACKER_OUT=str(self.judge(0)), BUDGET="60000", JOBS="8",
                                 SLOW_OUT="smuzero_pendulum_seed1")
        self.assertEqual(done.returncode, 0, done.stderr)
        steps = (self.tmp / "steps.log").read_text().splitlines()
        # results/robust/'s 50k S-MuZero for seed 1 and its judges, and no attacker trained by an agent.
        self.assertEqual([l for l in steps if l.endswith(" 50000")], ["train smuzero_pendulum_seed1 50000"])
        self.assertFalse([l for l in steps if l.startswith("adversary")])
        self.assertTrue((self.tmp / "more/smuzero_pendulum_seed1/report.json").is_file())
        self.assertTrue((self.tmp / "runs50k/smuzero_pendulum_seed1/checkpoint/state.json").is_file())
        # Seed 1's attacked agents started after the judge and trained against it.
        calls = (self.tmp / "calls.log").read_text().splitlines()
        judged = calls.index("robustness smuzero_pendulum_seed1")
        for agent in ("robustzero", "smuzero-worst"):
            self.assertGreater(calls.index(f"train {agent}_pendulum_seed1"), judged)
        used = json.loads((self.tmp / "runs/attacker_pendulum_seed1_eps0.2/adversary.json").read_text())
        self.assertEqual(used["victim"], str(self.tmp / "runs50k/smuzero_pendulum_seed1"))
        self.assertEqual(len(list((self.tmp / "out").glob("*/report.json"))), 8)

    def test_an_attacker_that_could_not_be_made_fails_its_attacked_agents_unstarted(self) -> None:
        done = self.budget_check(ATTACKER_OUT=str(self.judge(0)), NO_JUDGES="1")
        self.assertEqual(done.returncode, 1)
        self.assertIn("robustzero_pendulum_seed1 smuzero-worst_pendulum_seed1", done.stderr)
        calls = (self.tmp / "calls.log").read_text().splitlines()
        self.assertNotIn("train robustzero_pendulum_seed1", calls)
        self.assertNotIn("train smuzero-worst_pendulum_seed1", calls)
        self.assertFalse([c for c in calls if c.startswith("adversary")])
        self.assertIn("train smuzero-random_pendulum_seed1", calls)

    def test_a_judge_of_other_settings_is_not_taken_for_the_attacker(self) -> None:
        # results/robust/'s seed 0 judge is at eps 0.2: at eps 0.1 the driver makes seed 0's own
        # (instead of both attacked agents training one into the same folder at once).
        done = self.budget_check(ATTACKER_OUT=str(self.judge(0)), SEEDS="0", PENDULUM_EPS="0.1")
        self.assertEqual(done.returncode, 0, done.stderr)
        steps = (self.tmp / "steps.log").read_text().splitlines()
        self.assertIn("train smuzero_pendulum_seed0 50000", steps)
        self.assertFalse([l for l in steps if l.startswith("adversary")])
        used = json.loads((self.tmp / "runs/attacker_pendulum_seed0_eps0.1/adversary.json").read_text())
        self.assertEqual(used["eps"], 0.1)

    def test_unknown_env_is_refused(self) -> None:
        done = self.budget_check(ENV="hopper")
        self.assertEqual(done.returncode, 2)
        self.assertIn("ENV=cartpole or ENV=pendulum", done.stderr)


if __name__ == "__main__":
    unittest.main()
