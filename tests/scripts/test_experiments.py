"""The experiment driver, scripts/experiments.py, against a stand-in rz_train (stdlib only): how a
manifest expands into runs and command lines, that done runs are skipped, unfinished ones
resumed, training attackers made before the agents that train against them, failures reported
with their dependants left unstarted; and that the committed manifests describe the committed
reports. Nothing is trained. Run: python3 -m unittest discover tests/scripts
"""

import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import textwrap
import unittest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DRIVER = ROOT / "scripts" / "experiments.py"
sys.path.insert(0, str(ROOT / "scripts"))

import experiments as ex  # noqa: E402

# A stand-in for rz_train: logs "start|end <command> <out name>" and argv, writes what the
# driver and the summaries look for. FAIL / SLOW: comma-separated "<command>:<out name>".
FAKE_RZ_TRAIN = r'''#!/usr/bin/env python3
import json, os, pathlib, sys, time
argv = sys.argv[1:]
cmd, args, i = argv[0], {}, 1
while i < len(argv):
    args[argv[i][2:]] = argv[i + 1]
    i += 2
out = pathlib.Path(args.get("out") or args.get("resume"))
tag = f"{cmd}:{out.name}"
with open(os.environ["CALLS"], "a") as f:
    f.write(json.dumps({"start": tag, "argv": argv}) + "\n")
if tag in os.environ.get("SLOW", "").split(","):
    time.sleep(1.5)
if tag in os.environ.get("FAIL", "").split(","):
    sys.exit(3)
def metrics(run, seed, lines):
    with open(run / "metrics.jsonl", "a") as f:
        for k in lines:
            f.write(json.dumps({"env_steps": 1000 * k, "loss": seed + k / 8, "wall_s": time.time()}) + "\n")
if cmd == "train":
    if "resume" in args:
        steps = json.loads((out / "config.json").read_text())["env_steps"]
        metrics(out, 0, [2])
    else:
        steps = int(args["env-steps"])
        out.mkdir(parents=True)
        (out / "config.json").write_text(json.dumps({"env_steps": steps, "algo": args["algo"],
                                                     "seed": int(args["seed"])}))
        metrics(out, int(args["seed"]), [1, 2])
    (out / "checkpoint").mkdir(exist_ok=True)
    (out / "checkpoint" / "state.json").write_text(json.dumps({"env_steps": steps}))
    for f in ("model.bpk", "optimizer.bpk"):
        (out / "checkpoint" / f).write_bytes(b"weights")
elif cmd == "robustness":
    ckpt = pathlib.Path(args["checkpoint"])
    out.mkdir(parents=True, exist_ok=True)
    eps = args["eps"].split(",")[0]
    (out / "report.json").write_text(json.dumps({"format": 2, "checkpoint": str(ckpt), "at": [],
                                                 "natural": {"attack": "none", "mean": 0.0, "std": 0.0}}))
    if not os.environ.get("NO_JUDGES"):
        env = ckpt.name.split("_")[1]
        victim = json.loads((ckpt / "checkpoint" / "state.json").read_text())["env_steps"]
        adv = out / f"eps{eps}" / "adversaries" / f"ppo-default-s{args['adv-seed']}"
        adv.mkdir(parents=True, exist_ok=True)
        (adv / "actor.bpk").write_bytes(b"")
        (adv / "adversary.json").write_text(json.dumps({
            "algo": "ppo", "env": env, "seed": int(args["adv-seed"]), "eps": float(eps),
            "env_steps": int(args["adv-steps"]), "victim": str(ckpt), "victim_env_steps": victim,
            "config": {"ppo": {"num_envs": 16, "rollout_steps": 64}}}))
with open(os.environ["CALLS"], "a") as f:
    f.write(json.dumps({"end": tag}) + "\n")
'''

A = """
runs = "runs/a"
steps = 50000
eps = { pendulum = 0.2 }
smuzero_from = "runs/core"
attacker = "self"

[judges.robustness]
episodes = 50
seed = 12345
adv_steps = { pendulum = 80000 }

[[group]]
envs = ["pendulum"]
seeds = [0]
variants = ["smuzero", "robustzero/cl", "smuzero-random"]

[[group]]
envs = ["pendulum"]
seeds = [0]
variants = ["smuzero-worst"]
config = "configs/refresh.json"
suffix = "-refresh"
"""


class DriverTest(unittest.TestCase):
    def setUp(self) -> None:
        self.tmp = pathlib.Path(tempfile.mkdtemp())
        self.addCleanup(shutil.rmtree, self.tmp)
        fake = self.tmp / "target" / "debug" / "rz_train"
        fake.parent.mkdir(parents=True)
        fake.write_text(FAKE_RZ_TRAIN)
        fake.chmod(0o755)
        (self.tmp / "configs").mkdir()
        (self.tmp / "configs" / "refresh.json").write_text('{"robust": {"adversary_refresh_every": 5000}}')
        self.calls_file = self.tmp / "calls.jsonl"

    def manifest(self, family: str, text: str) -> pathlib.Path:
        path = self.tmp / "results" / family / "manifest.toml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
        return path

    def driver(self, *args: str, **env: str) -> subprocess.CompletedProcess:
        e = dict(os.environ, CARGO_TARGET_DIR=str(self.tmp / "target"), CALLS=str(self.calls_file), **env)
        e.pop("SKIP_BUILD", None)
        return subprocess.run([sys.executable, str(DRIVER), "--root", str(self.tmp), *args], env=e,
                              capture_output=True, text=True, timeout=60)

    def run_driver(self, *args: str, **env: str) -> subprocess.CompletedProcess:
        return self.driver("run", "--skip-build", "--no-summary", *args, **env)

    def calls(self) -> list:
        """The stand-in's argv lists, in start order."""
        if not self.calls_file.exists():
            return []
        return [d["argv"] for d in map(json.loads, self.calls_file.read_text().splitlines()) if "argv" in d]

    def events(self) -> list:
        return [d.get("start") and "start " + d["start"] or "end " + d["end"]
                for d in map(json.loads, self.calls_file.read_text().splitlines())]

    def tags(self) -> list:
        return [f"{a[0]} {pathlib.Path(a[a.index('--out') + 1] if '--out' in a else a[2]).name}" for a in self.calls()]

    def finished_run(self, path: str, steps: int = 50000, done: int | None = None) -> None:
        run = self.tmp / path
        (run / "checkpoint").mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"env_steps": steps}))
        (run / "metrics.jsonl").write_text("{}\n")
        (run / "checkpoint" / "state.json").write_text(json.dumps({"env_steps": steps if done is None else done}))

    def report(self, family: str, name: str) -> pathlib.Path:
        rep = self.tmp / "results" / family / name
        rep.mkdir(parents=True)
        for f in ("report.json", "train_metrics.jsonl", "train_config.json"):
            (rep / f).write_text("{}\n")
        return rep

    def judge(self, family: str, env: str, seed: int, eps: float = 0.2, adv_steps: int = 80000,
              victim_steps: int = 50000) -> None:
        """A complete S-MuZero report with its PPO judge (a stand-in training attacker)."""
        rep = self.report(family, f"smuzero_{env}_seed{seed}")
        (rep / "adversary_ppo").mkdir()
        (rep / "adversary_ppo" / "actor.bpk").write_bytes(b"judge")
        (rep / "adversary_ppo" / "adversary.json").write_text(json.dumps({
            "algo": "ppo", "env": env, "seed": seed, "eps": eps, "env_steps": adv_steps + 100,
            "victim": f"runs/core/smuzero_{env}_seed{seed}", "victim_env_steps": victim_steps,
            "config": {"ppo": {"num_envs": 16, "rollout_steps": 64}}}))


class ExpansionTest(DriverTest):
    def test_runs_expand_into_the_former_scripts_command_lines(self) -> None:
        self.manifest("a", A)
        self.finished_run("runs/core/smuzero_pendulum_seed0")  # results/core's S-MuZero, reused
        done = self.run_driver()
        self.assertEqual(done.returncode, 0, done.stderr)
        calls = self.calls()
        judge = lambda run, rep: ["robustness", "--checkpoint", run, "--eps", "0.2", "--out", rep, "--episodes", "50",
                                  "--adv-steps", "80000", "--seed", "12345", "--adv-seed", "0", "--ppo-seeds", "1",
                                  "--ppo-settings", "default", "--corners", "0"]
        self.assertEqual(calls[0], judge("runs/core/smuzero_pendulum_seed0", "results/a/smuzero_pendulum_seed0"))
        attacker = "ppo:runs/a/attacker_pendulum_seed0_eps0.2"
        expected = [
            ["train", "--env", "pendulum", "--algo", "robustzero", "--env-steps", "50000", "--seed", "0", "--eps",
             "0.2", "--out", "runs/a/robustzero-cl_pendulum_seed0", "--ablation", "cl", "--adversary", attacker],
            ["train", "--env", "pendulum", "--algo", "smuzero-worst", "--env-steps", "50000", "--seed", "0", "--eps",
             "0.2", "--out", "runs/a/smuzero-worst-refresh_pendulum_seed0", "--adversary", attacker,
             "--config", "configs/refresh.json"],
            ["train", "--env", "pendulum", "--algo", "smuzero-random", "--env-steps", "50000", "--seed", "0", "--eps",
             "0.2", "--out", "runs/a/smuzero-random_pendulum_seed0"],
        ]
        for argv in expected:
            self.assertIn(argv, calls)
            name = pathlib.Path(argv[argv.index("--out") + 1]).name
            self.assertIn(judge(f"runs/a/{name}", f"results/a/{name}"), calls)
        self.assertEqual(len(calls), 7)
        for name in ("smuzero", "robustzero-cl", "smuzero-random", "smuzero-worst-refresh"):
            rep = self.tmp / "results/a" / f"{name}_pendulum_seed0"
            self.assertTrue((rep / "train_metrics.jsonl").is_file() and (rep / "train_config.json").is_file(), name)
        copied = self.tmp / "runs/a/attacker_pendulum_seed0_eps0.2"
        self.assertEqual(sorted(p.name for p in copied.iterdir()), ["actor.bpk", "adversary.json"])
        self.assertTrue((self.tmp / "runs/a/logs/robustzero-cl_pendulum_seed0.log").is_file())

    def test_smuzero_without_a_finished_core_run_trains_in_runs(self) -> None:
        self.manifest("a", A)
        self.run_driver("--only", "variant=smuzero")
        self.assertEqual(self.calls()[0], ["train", "--env", "pendulum", "--algo", "smuzero", "--env-steps", "50000",
                                           "--seed", "0", "--out", "runs/a/smuzero_pendulum_seed0"])

    def test_inline_overrides_become_one_overlay_file(self) -> None:
        self.manifest("a", A.replace('suffix = "-refresh"', 'suffix = "-refresh"\noverrides = { robust = { c3 = 0.25 } }'))
        self.judge("a", "pendulum", 0)
        self.run_driver("--only", "variant=smuzero-worst-refresh")
        argv = self.calls()[0]
        overlay = self.tmp / argv[argv.index("--config") + 1]
        self.assertEqual(json.loads(overlay.read_text()), {"robust": {"adversary_refresh_every": 5000, "c3": 0.25}})

    def test_selectors(self) -> None:
        fam = ex.parse_family("a", self.manifest("a", A), ex.tomllib.loads(A), self.tmp)
        names = lambda *sel: [r.run_name for r in ex.select([fam], list(sel))]
        self.assertEqual(len(names()), 4)
        self.assertEqual(names("a"), names())
        self.assertEqual(names("variant=robustzero/cl"), ["robustzero-cl_pendulum_seed0"])
        self.assertEqual(names("variant=smuzero-random", "name=smuzero_pendulum_seed0"),
                         ["smuzero_pendulum_seed0", "smuzero-random_pendulum_seed0"])
        self.assertEqual(names("family=b"), [])

    def test_bad_manifests_are_refused_before_anything_runs(self) -> None:
        for bad, says in ((A.replace('"robustzero/cl"', '"robustzero/xx"'), "unknown variant"),
                          (A.replace("[judges.robustness]", "[judges.eval]"), "judges"),
                          (A.replace('suffix = "-refresh"', 'suffix = "-refresh"\nbogus = 1'), "group 2"),
                          (A.replace('variants = ["smuzero-worst"]', 'variants = ["smuzero"]'), "smuzero takes no")):
            self.manifest("a", bad)
            done = self.run_driver()
            self.assertEqual(done.returncode, 2, says)
            self.assertIn(says, done.stderr)
        self.assertEqual(self.calls(), [])


class SkipAndResumeTest(DriverTest):
    def test_complete_reports_train_nothing_even_without_run_folders(self) -> None:
        self.manifest("a", A)
        for name in ("smuzero", "robustzero-cl", "smuzero-random", "smuzero-worst-refresh"):
            self.report("a", f"{name}_pendulum_seed0")
        done = self.run_driver()
        self.assertEqual(done.returncode, 0, done.stderr)
        self.assertIn("nothing to do", done.stdout)
        self.assertEqual(self.calls(), [])
        self.assertIn("4 done", self.driver("status").stdout)

    def test_an_unfinished_run_is_resumed_and_a_finished_one_only_judged(self) -> None:
        self.manifest("a", A)
        self.judge("a", "pendulum", 0)
        self.finished_run("runs/a/robustzero-cl_pendulum_seed0", done=20000)
        self.finished_run("runs/a/smuzero-random_pendulum_seed0", done=30000)
        self.finished_run("runs/a/smuzero-worst-refresh_pendulum_seed0")
        status = self.driver("status").stdout
        self.assertIn("robustzero-cl_pendulum_seed0: resume", status)
        self.assertIn("smuzero-worst-refresh_pendulum_seed0: judge", status)
        done = self.run_driver()
        self.assertEqual(done.returncode, 0, done.stderr)
        trains = [a for a in self.calls() if a[0] == "train"]
        self.assertEqual(sorted(trains), [
            ["train", "--resume", "runs/a/robustzero-cl_pendulum_seed0", "--adversary",
             "ppo:runs/a/attacker_pendulum_seed0_eps0.2"],
            ["train", "--resume", "runs/a/smuzero-random_pendulum_seed0"]])
        self.assertEqual(sorted(self.tags()), sorted([
            "train robustzero-cl_pendulum_seed0", "robustness robustzero-cl_pendulum_seed0",
            "train smuzero-random_pendulum_seed0", "robustness smuzero-random_pendulum_seed0",
            "robustness smuzero-worst-refresh_pendulum_seed0"]))

    def test_a_finished_attacked_run_is_judged_without_waiting_for_an_attacker(self) -> None:
        self.manifest("a", A)
        self.finished_run("runs/a/smuzero-worst-refresh_pendulum_seed0")
        done = self.run_driver("--only", "variant=smuzero-worst-refresh")
        self.assertEqual(done.returncode, 0, done.stderr)
        self.assertEqual(self.tags(), ["robustness smuzero-worst-refresh_pendulum_seed0"])

    def test_a_checkpoint_of_another_budget_is_trained_afresh(self) -> None:
        self.manifest("a", A)
        self.finished_run("runs/a/smuzero-random_pendulum_seed0", steps=100000, done=20000)
        self.run_driver("--only", "variant=smuzero-random")
        self.assertEqual(self.calls()[0][:2], ["train", "--env"])

    def test_force_judges_again_and_trains_only_what_is_unfinished(self) -> None:
        self.manifest("a", A)
        self.report("a", "smuzero-random_pendulum_seed0")
        self.finished_run("runs/a/smuzero-random_pendulum_seed0")
        done = self.run_driver("--force", "--only", "variant=smuzero-random")
        self.assertEqual(done.returncode, 0, done.stderr)
        self.assertEqual(self.tags(), ["robustness smuzero-random_pendulum_seed0"])


class AttackerTest(DriverTest):
    def test_attacked_agents_start_after_the_judge_they_train_against(self) -> None:
        self.manifest("a", A)
        done = self.run_driver("--jobs", "4", SLOW="robustness:smuzero_pendulum_seed0")
        self.assertEqual(done.returncode, 0, done.stderr)
        events = self.events()
        judged = events.index("end robustness:smuzero_pendulum_seed0")
        for name in ("robustzero-cl", "smuzero-worst-refresh"):
            self.assertGreater(events.index(f"start train:{name}_pendulum_seed0"), judged)
        # S-MuZero-random needs no attacker: it ran beside S-MuZero.
        self.assertLess(events.index("start train:smuzero-random_pendulum_seed0"), judged)
        used = json.loads((self.tmp / "runs/a/attacker_pendulum_seed0_eps0.2/adversary.json").read_text())
        self.assertEqual(used["victim"], "runs/a/smuzero_pendulum_seed0")

    def test_a_training_attacker_already_in_runs_is_kept(self) -> None:
        self.manifest("a", A)
        adv = self.tmp / "runs/a/attacker_pendulum_seed0_eps0.2"
        adv.mkdir(parents=True)
        (adv / "adversary.json").write_text('{"mine": 1}')
        self.run_driver("--only", "variant=robustzero-cl")
        self.assertEqual(self.tags(), ["train robustzero-cl_pendulum_seed0", "robustness robustzero-cl_pendulum_seed0"])
        self.assertEqual(json.loads((adv / "adversary.json").read_text()), {"mine": 1})

    def test_a_stale_attacker_folder_is_replaced(self) -> None:
        self.manifest("a", A)
        self.judge("a", "pendulum", 0)
        stale = self.tmp / "runs/a/attacker_pendulum_seed0_eps0.2"
        stale.mkdir(parents=True)
        (stale / "actor.bpk").write_bytes(b"half")  # an interrupted copy: no adversary.json
        self.run_driver("--only", "variant=robustzero-cl")
        self.assertEqual((stale / "actor.bpk").read_bytes(), b"judge")
        self.assertEqual([p.name for p in stale.parent.glob("attacker_*")], [stale.name])

    def test_another_familys_attacker_and_its_source_job_added_when_missing(self) -> None:
        self.manifest("a", A)
        self.manifest("more", A.replace("seeds = [0]", "seeds = [1]", 1).split("[[group]]")[0]
                      + '[[group]]\nenvs = ["pendulum"]\nseeds = [1]\nvariants = ["smuzero"]\n')
        self.manifest("big", A.replace("steps = 50000", "steps = 100000").replace('smuzero_from = "runs/core"\n', "")
                      .replace('attacker = "self"', 'attacker = ["a", "more"]').replace('runs = "runs/a"', 'runs = "runs/big"')
                      .split("[[group]]")[0] + '[[group]]\nenvs = ["pendulum"]\nseeds = [0, 1]\nvariants = ["robustzero"]\n')
        self.judge("a", "pendulum", 0)
        done = self.run_driver("results/big/manifest.toml", "--jobs", "3")
        self.assertEqual(done.returncode, 0, done.stderr)
        self.assertIn("more/smuzero_pendulum_seed1: train (needed as a training attacker)", done.stdout)
        events = self.events()
        self.assertGreater(events.index("start train:robustzero_pendulum_seed1"),
                           events.index("end robustness:smuzero_pendulum_seed1"))
        self.assertIn(["train", "--env", "pendulum", "--algo", "robustzero", "--env-steps", "100000", "--seed", "0",
                       "--eps", "0.2", "--out", "runs/big/robustzero_pendulum_seed0",
                       "--adversary", "ppo:runs/big/attacker_pendulum_seed0_eps0.2"], self.calls())
        # The 50k S-MuZero of "more" (its own budget), judged into its own folder.
        self.assertIn(["train", "--env", "pendulum", "--algo", "smuzero", "--env-steps", "50000", "--seed", "1",
                       "--out", "runs/a/smuzero_pendulum_seed1"], self.calls())
        self.assertTrue((self.tmp / "results/more/smuzero_pendulum_seed1/report.json").is_file())
        self.assertEqual((self.tmp / "runs/big/attacker_pendulum_seed0_eps0.2/actor.bpk").read_bytes(), b"judge")

    def test_an_attacker_of_another_eps_is_a_manifest_error(self) -> None:
        self.manifest("a", A)
        self.manifest("b", A.replace("pendulum = 0.2", "pendulum = 0.1").replace('attacker = "self"', 'attacker = ["a"]')
                      .replace('runs = "runs/a"', 'runs = "runs/b"').split("[[group]]")[0]
                      + '[[group]]\nenvs = ["pendulum"]\nseeds = [0]\nvariants = ["robustzero"]\n')
        done = self.run_driver("results/b/manifest.toml")
        self.assertEqual(done.returncode, 2)
        self.assertIn("trained at eps 0.2, not the eps 0.1", done.stderr)


    def test_weights_is_a_boolean(self) -> None:
        self.manifest("a", A.replace('variants = ["smuzero", "robustzero/cl", "smuzero-random"]',
                                     'variants = ["smuzero", "robustzero/cl", "smuzero-random"]\nweights = "no"'))
        done = self.run_driver("--dry-run")
        self.assertEqual(done.returncode, 2)
        self.assertIn("weights is true or false", done.stderr)


P = """
runs = "runs/p"
steps = 50000
eps = { cartpole = 0.2 }
post = ["protocols"]

[judges.protocols]
adv_steps = { cartpole = 50000 }
eps = { cartpole = [0.1] }
ppo_seeds = 2

[[group]]
envs = ["cartpole"]
seeds = [3, 5]
variants = ["smuzero", "robustzero", "smuzero-random"]
"""


class ProtocolsTest(DriverTest):
    def test_transfer_attackers_pair_seeds_and_the_odd_one_takes_the_first(self) -> None:
        self.manifest("p", P.replace("seeds = [3, 5]", "seeds = [0, 1, 2, 3, 4]"))
        done = self.run_driver("--jobs", "2")
        self.assertEqual(done.returncode, 0, done.stderr)
        by = {self.tags()[i]: a for i, a in enumerate(self.calls())}
        for seed, other in ((0, 1), (1, 0), (2, 3), (3, 2), (4, 0)):
            argv = by[f"robustness robustzero_cartpole_seed{seed}"]
            self.assertEqual(argv[argv.index("--transfer") + 1], f"runs/p/attacker_cartpole_seed{other}_eps0.2")

    def test_judges_read_their_seeds_attacker_as_seen_and_the_next_seeds_as_transfer(self) -> None:
        self.manifest("p", P)
        done = self.run_driver("--jobs", "2")
        self.assertEqual(done.returncode, 0, done.stderr)
        by = {self.tags()[i]: a for i, a in enumerate(self.calls())}
        smu = by["robustness smuzero_cartpole_seed3"]
        self.assertEqual(smu[smu.index("--eps") + 1], "0.2,0.1")
        self.assertEqual(smu[smu.index("--ppo-seeds") + 1], "2")
        self.assertNotIn("--seen", smu, "S-MuZero's judge trains the attacker itself")
        self.assertNotIn("--transfer", smu)
        for seed, other in ((3, 5), (5, 3)):
            for agent in ("robustzero", "smuzero-random"):
                argv = by[f"robustness {agent}_cartpole_seed{seed}"]
                self.assertEqual(argv[argv.index("--seen") + 1], f"runs/p/attacker_cartpole_seed{seed}_eps0.2")
                self.assertEqual(argv[argv.index("--transfer") + 1], f"runs/p/attacker_cartpole_seed{other}_eps0.2")
                self.assertTrue((self.tmp / f"runs/p/attacker_cartpole_seed{other}_eps0.2/adversary.json").is_file())
        events = self.events()
        for agent in ("robustzero_cartpole_seed3", "smuzero-random_cartpole_seed3"):
            judged = events.index(f"start robustness:{agent}")
            for src in ("smuzero_cartpole_seed3", "smuzero_cartpole_seed5"):
                self.assertLess(events.index(f"end robustness:{src}"), judged, (agent, src))

    def test_the_agent_is_exported_beside_its_report(self) -> None:
        self.manifest("p", P)
        done = self.run_driver("--only", "name=smuzero_cartpole_seed3")
        self.assertEqual(done.returncode, 0, done.stderr)
        agent = self.tmp / "results/p/smuzero_cartpole_seed3/agent"
        self.assertTrue((agent / "config.json").is_file())
        self.assertTrue((agent / "checkpoint" / "state.json").is_file())
        self.assertTrue((agent / "checkpoint" / "model.bpk").is_file())
        self.assertFalse((agent / "checkpoint" / "optimizer.bpk").exists())

    def test_a_groups_judge_eps_replaces_the_familys_extra_budgets(self) -> None:
        self.manifest("p", P.replace('variants = ["smuzero", "robustzero", "smuzero-random"]',
                                     'variants = ["smuzero"]\njudge_eps = [0.1, 0.05]\n\n[[group]]\n'
                                     'envs = ["cartpole"]\nseeds = [3, 5]\nvariants = ["robustzero"]'))
        done = self.run_driver("--dry-run")
        self.assertEqual(done.returncode, 0, done.stderr)
        lines = [l for l in done.stdout.splitlines() if "rz_train robustness" in l]
        smu = next(l for l in lines if "smuzero_cartpole_seed3" in l)
        rz = next(l for l in lines if "robustzero_cartpole_seed3" in l)
        self.assertIn("--eps 0.2,0.1,0.05 ", smu)
        self.assertIn("--eps 0.2,0.1 ", rz)
        self.manifest("p", A.replace('variants = ["smuzero", "robustzero/cl", "smuzero-random"]',
                                     'variants = ["smuzero"]\njudge_eps = [0.1]'))
        self.assertEqual(self.run_driver("--dry-run").returncode, 2, "judge_eps needs [judges.protocols]")

    def test_protocol_keys_are_checked(self) -> None:
        for bad in (P.replace("ppo_seeds = 2", "ppo_sedes = 2"), P.replace("eps = { cartpole = [0.1] }",
                                                                            "eps = { cartpole = [0.2] }"),
                    P.replace("ppo_seeds = 2", 'ppo_settings = ["entropy"]')):
            self.manifest("p", bad)
            done = self.run_driver("--dry-run")
            self.assertEqual(done.returncode, 2, bad)
            self.assertIn("manifest error", done.stderr)


class FailureTest(DriverTest):
    def test_a_failed_run_is_reported_and_its_dependants_not_started(self) -> None:
        self.manifest("a", A)
        done = self.run_driver("--jobs", "2", FAIL="train:smuzero_pendulum_seed0")
        self.assertEqual(done.returncode, 1)
        self.assertIn("failed: a/smuzero_pendulum_seed0", done.stderr)
        for name in ("robustzero-cl", "smuzero-worst-refresh"):
            self.assertIn(f"a/{name}_pendulum_seed0: not started: a/smuzero_pendulum_seed0 failed", done.stderr)
            self.assertNotIn(f"train {name}_pendulum_seed0", self.tags())
        self.assertIn("robustness smuzero-random_pendulum_seed0", self.tags())
        self.assertIn("exit 3", (self.tmp / "runs/a/logs/smuzero_pendulum_seed0.log").read_text())

    def test_a_judge_that_is_not_the_attacker_fails_its_agents_unstarted(self) -> None:
        self.manifest("a", A)
        self.judge("a", "pendulum", 0, adv_steps=30000)  # another adversary budget
        done = self.run_driver("--only", "variant=robustzero-cl")
        self.assertEqual(done.returncode, 1)
        self.assertIn("no reusable training attacker", done.stderr)
        self.assertIn("env_steps", done.stderr)
        self.assertEqual(self.calls(), [])

    def test_a_source_without_judge_fails_its_agents(self) -> None:
        self.manifest("a", A)
        done = self.run_driver("--only", "variant=robustzero-cl", NO_JUDGES="1")
        self.assertEqual(done.returncode, 1)
        self.assertIn("holds no adversary", done.stderr)
        self.assertNotIn("train robustzero-cl_pendulum_seed0", self.tags())


class SummaryAndVerifyTest(DriverTest):
    def test_summarize_runs_the_post_steps_of_the_families_tasks(self) -> None:
        self.manifest("a", A.replace("eps = { pendulum = 0.2 }", "eps = { pendulum = 0.2, cartpole = 0.2 }")
                      .replace('attacker = "self"', 'attacker = "self"\npost = ["reference_returns", '
                               '"pendulum_failures", "summarize"]'))
        self.report("a", "smuzero_pendulum_seed0")
        done = self.driver("summarize", "--dry-run")
        self.assertEqual(done.returncode, 0, done.stderr)
        out = done.stdout
        self.assertNotIn("cartpole_reference_returns", out)  # no CartPole run in the family
        self.assertIn("scripts/pendulum_failures.py results/a", out)
        self.assertIn("scripts/summarize_robust.py results/a", out)

    def test_verify_compares_the_first_metrics_lines(self) -> None:
        self.manifest("a", A)
        self.judge("a", "pendulum", 0)
        rep = self.tmp / "results/a/robustzero-cl_pendulum_seed0"
        rep.mkdir()
        lines = [{"env_steps": 1000 * k, "loss": k / 8, "wall_s": 1.0} for k in (1, 2)]
        (rep / "train_metrics.jsonl").write_text("".join(json.dumps(d) + "\n" for d in lines))
        done = self.driver("verify", "results/a/manifest.toml", "robustzero-cl_pendulum_seed0")
        self.assertEqual(done.returncode, 0, done.stdout + done.stderr)
        self.assertIn("line 2 (env_steps 2000): identical", done.stdout)
        self.assertIn("--adversary ppo:results/a/smuzero_pendulum_seed0/adversary_ppo", done.stdout)
        lines[1]["loss"] = 9.0
        (rep / "train_metrics.jsonl").write_text("".join(json.dumps(d) + "\n" for d in lines))
        done = self.driver("verify", "results/a/manifest.toml", "robustzero-cl_pendulum_seed0")
        self.assertEqual(done.returncode, 1)
        self.assertIn("DIFFERENT", done.stdout)


class CommittedManifestsTest(unittest.TestCase):
    """results/*/manifest.toml against the committed reports they claim to make."""

    def setUp(self) -> None:
        self.cat = ex.Catalogue(ROOT, ROOT / "results")
        self.fams = [self.cat.load_path(p) for p in self.cat.manifests()]
        self.cat.check(self.fams)

    def test_the_committed_results_fit_issue_30s_budget(self) -> None:
        # Issue 30: the checked-out results/ is at most 25 MB. A new committed result that
        # passes it retires what it supersedes (git keeps history) instead of stacking.
        listed = subprocess.run(["git", "ls-files", "-z", "results"], cwd=ROOT, check=True,
                                capture_output=True).stdout.split(b"\0")
        size = sum((ROOT / f.decode()).stat().st_size for f in listed if f and (ROOT / f.decode()).is_file())
        self.assertGreater(size, 0)
        self.assertLessEqual(size, 25_000_000, f"tracked results/ is {size / 1e6:.2f} MB")

    def test_every_results_folder_has_a_manifest(self) -> None:
        folders = sorted(p.name for p in (ROOT / "results").iterdir() if p.is_dir())
        self.assertEqual(sorted(f.name for f in self.fams), folders)

    def test_each_robust_manifest_makes_exactly_its_folders_reports(self) -> None:
        for fam in (f for f in self.fams if f.kind == "robust"):
            committed = sorted(p.parent.name for p in (ROOT / fam.out).glob("*/report.json"))
            self.assertEqual(sorted(r.run_name for r in fam.members), committed, fam.name)
            for run in fam.members:
                where = f"{fam.name}/{run.run_name}"
                report = json.loads((ROOT / run.rep / "report.json").read_text())
                allowed = {run.own_dir()} | ({f"{fam.smuzero_from}/{run.run_name}"} if fam.smuzero_from else set())
                self.assertIn(report["checkpoint"], allowed, where)
                adv = fam.judge["adv_steps"][run.env]
                if run.protocols:  # format 2: every budget, the portfolio's default PPO of this seed
                    self.assertEqual(([a["eps"] for a in report["at"]], report["episodes"], report["seed"],
                                      report["agent_env_steps"]),
                                     (run.budgets, fam.judge["episodes"], fam.judge["seed"], run.steps), where)
                    ppo = next(r["adversary"] for r in report["at"][0]["adaptive"]
                               if r["attack"] == f"ppo-default-s{run.seed}")
                    self.assertTrue(adv <= ppo["env_steps"] < adv + 1024 and ppo["seed"] == run.seed, where)
                    model = f"{run.rep}/agent/checkpoint/model.bpk"
                    if run.weights:  # committed, so any later attack can re-judge it
                        self.assertTrue((ROOT / model).is_file(), where)
                    else:  # the manifest says its weights stay out: results/.gitignore must agree
                        ignored = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "-q", model])
                        self.assertEqual(ignored.returncode, 0, f"{where}: weights = false but {model} is not ignored")
                    self.assertTrue((ROOT / run.rep / "agent" / "config.json").is_file(), where)
                else:
                    self.assertEqual((report["eps"], report["episodes"], report["seed"], report["agent_env_steps"]),
                                     (run.eps, fam.judge["episodes"], fam.judge["seed"], run.steps), where)
                    ppo = report["ppo_adversary"]["meta"]
                    rollout = ppo["config"]["ppo"]["num_envs"] * ppo["config"]["ppo"]["rollout_steps"]
                    self.assertTrue(adv <= ppo["env_steps"] < adv + rollout and ppo["seed"] == run.seed, where)
                config = json.loads((ROOT / run.rep / "train_config.json").read_text())
                robust = config.get("robust") or {}
                self.assertEqual((config["algo"], config["seed"], config["env_steps"], robust.get("ablation")),
                                 (run.algo, run.seed, run.steps, run.ablation), where)
                self.assertEqual(bool(robust.get("adversary_refresh_every")), run.name.endswith("-refresh"), where)
                if run.attacked:  # its training attacker is committed and is the judge it names
                    src = self.cat.source_of(run)
                    self.assertIsNone(ex.same_attacker(ROOT / ex.judge_attacker_dir(src, ROOT), src), where)

    def test_nothing_to_do_on_the_committed_results(self) -> None:
        done = subprocess.run([sys.executable, str(DRIVER), "run", "--dry-run"], capture_output=True, text=True)
        self.assertEqual((done.returncode, done.stdout.strip()), (0, "nothing to do: every selected report is there"))

    def test_the_index_lists_every_family_with_current_headlines(self) -> None:
        index = json.loads((ROOT / "results" / "index.json").read_text())
        by_name = {e["name"]: e for e in index["families"]}
        self.assertEqual(sorted(by_name), sorted(f.name for f in self.fams))
        for fam in self.fams:
            e = by_name[fam.name]
            self.assertEqual((e["folder"], e["manifest"], e["command"]), (fam.out, fam.manifest, fam.command))
            self.assertEqual(e["headline"], ex.headline(fam, ROOT / fam.out), f"{fam.name}: rerun experiments.py index")

    def test_the_readme_answers_table_is_current(self) -> None:
        text = (ROOT / "results" / "README.md").read_text()
        block = text.split(ex.ANSWERS_BEGIN + "\n", 1)[1].split(ex.ANSWERS_END, 1)[0]
        self.assertEqual(block.splitlines(), ex.answers(self.cat, self.fams), "rerun experiments.py index")
        block = text.split(ex.PROTOCOLS_BEGIN + "\n", 1)[1].split(ex.PROTOCOLS_END, 1)[0]
        self.assertEqual(block.splitlines(), ex.protocol_answers(self.cat, self.fams), "rerun experiments.py index")
        self.assertFalse([line for line in text.splitlines() if len(line) > 160])


if __name__ == "__main__":
    unittest.main()
