"""Which steps scripts/reproduce_robust_results.sh runs for a given VARIANTS (stdlib only): the
script is run against a stand-in rz_train that records its calls and writes the files the
script checks for, so nothing is trained. Run: python3 -m unittest discover tests/scripts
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
cmd="$1"; shift; out=""; steps=""
while [ $# -gt 0 ]; do
  case "$1" in --out) out="$2"; shift ;; --env-steps) steps="$2"; shift ;; esac; shift
done
echo "$cmd $(basename "$out")" >> "$CALLS"
mkdir -p "$out"
case "$cmd" in
  train) mkdir -p "$out/checkpoint"; echo "{\"env_steps\": $steps}" > "$out/checkpoint/state.json"
         echo '{}' > "$out/metrics.jsonl"; echo '{}' > "$out/config.json" ;;
  adversary) echo '{}' > "$out/adversary.json"; : > "$out/actor.bpk" ;;
  robustness) echo '{}' > "$out/report.json" ;;
esac
"""


class StepSelectionTest(unittest.TestCase):
    def setUp(self) -> None:
        self.tmp = pathlib.Path(tempfile.mkdtemp())
        fake = self.tmp / "target" / "debug" / "rz_train"
        fake.parent.mkdir(parents=True)
        fake.write_text(FAKE_RZ_TRAIN)
        fake.chmod(0o755)
        self.addCleanup(shutil.rmtree, self.tmp)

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
        return calls.read_text().split("\n")[:-1]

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
        judged = self.tmp / "judged" / "smuzero_pendulum_seed0" / "adversary_ppo"
        judged.mkdir(parents=True)
        (judged / "actor.bpk").write_bytes(b"")
        (judged / "adversary.json").write_text(json.dumps({
            "algo": "ppo", "env": "pendulum", "seed": 0, "eps": 0.2, "env_steps": 80000,
            "victim": "runs/robust/smuzero_pendulum_seed0", "victim_env_steps": 50000,
            "config": {"ppo": {"num_envs": 8, "rollout_steps": 256}}}))
        self.assertEqual(self.calls("robustzero/cl", ATTACKER_OUT=str(self.tmp / "judged")),
                         ["train robustzero-cl_pendulum_seed0",
                          "robustness robustzero-cl_pendulum_seed0"])
        self.assertTrue((self.tmp / "runs/attacker_pendulum_seed0_eps0.2/adversary.json").is_file())


if __name__ == "__main__":
    unittest.main()
