#!/usr/bin/env python3
"""The experiment driver: results/<family>/manifest.toml files in, results/<family>/ out.

    python3 scripts/experiments.py run [MANIFEST...] [--only SEL]... [--jobs N] [--force] [--dry-run]
    python3 scripts/experiments.py status [MANIFEST...] [--only SEL]... [--all]
    python3 scripts/experiments.py summarize [MANIFEST...]
    python3 scripts/experiments.py verify MANIFEST RUN [--lines 2]
    python3 scripts/experiments.py index

With no MANIFEST, every results/*/manifest.toml that this driver runs (`kind = "robust"`).

A manifest (TOML) holds one experiment family: env x seed x variant x overrides, the budget and
the judges; see results/robust/manifest.toml for a commented one. Each run is one agent,
`<name>_<env>_seed<k>` (name: the variant, robustzero/cl -> robustzero-cl, plus the group's
suffix), and one job: the same command lines the former scripts/reproduce_robust_results.sh ran
(last at commit 784baf2), logged to RUNS/logs/<run>.log:

  train    rz_train train --env E --algo A --env-steps STEPS --seed K [--eps EPS] --out RUN
           [--ablation X] [--adversary ppo:RUNS/attacker_E_seedK_epsEPS] [--config FILE]
           (S-MuZero: no --eps; smuzero-random: no --adversary; the group's config or overrides)
           (`train --resume RUN` when RUN holds an unfinished checkpoint of this budget; nothing
           when RUN finished, or for S-MuZero when smuzero_from/<run> finished the budget)
  judge    rz_train robustness --checkpoint RUN --eps EPS --out results/<family>/<run>
           --episodes N --adv-steps ADV --seed 12345 --adv-seed K, then RUN's metrics.jsonl and
           config.json copied beside the report (train_metrics.jsonl, train_config.json)
  done     the report folder has report.json, train_metrics.jsonl and train_config.json: the
           run is skipped, and nothing of it is trained even where runs/ is empty (--force
           judges it again, training only what is not finished)

The training attacker of an attacked agent (robustzero*, smuzero-worst) is the PPO judge of the
S-MuZero of the same env and seed (`attacker`: this family's, or the first listed family's that
has that seed), the very adversary::train call a separate `rz_train adversary` would make. Its
job runs first: the agent starts once that report is there, and gets the judge copied to
RUNS/attacker_<env>_seed<k>_eps<eps> (kept when already there). A source job outside --only is
added. A failed job is reported by name with its log; the agents waiting for it are not started.
Up to --jobs jobs run at once, all children of this one process (one session, as
sched_autogroup wants); logs in RUNS/logs/<run>.log. Then `summarize` for every family that ran
something: scripts/cartpole_reference_returns.py, scripts/pendulum_failures.py (for the tasks
the family has) and scripts/summarize_robust.py, then results/index.json.

`verify` retrains one committed run of a manifest for its first LINES metrics lines (against the
committed training attacker) and compares them with its train_metrics.jsonl, wall_s aside
(exit 0: identical). `index` writes results/index.json: every family, its manifest, the commit
and date of its data, headline numbers and its command.

Selectors (--only, any number, a run matching one is selected): a family name, or
key=value[,key=value...] with keys family, env, seed, variant (robustzero-cl or robustzero/cl)
and name (robustzero-cl_pendulum_seed1). Standard library only; RZ_CACHE and CARGO_TARGET_DIR as
everywhere (scripts/rzenv.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import hashlib
import json
import os
import pathlib
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import reports  # noqa: E402
import rzenv  # noqa: E402

ENVS = ("cartpole", "pendulum")
ALGOS = ("smuzero", "robustzero", "smuzero-worst", "smuzero-random")
ABLATIONS = ("cl", "w1", "w2", "only-wc", "only-rc")
ATTACKED = ("robustzero", "smuzero-worst")  # trained under the worst-case attacker
POST = ("reference_returns", "pendulum_failures", "summarize", "protocols")
FAMILY_KEYS = {"kind", "about", "runs", "steps", "eps", "attacker", "smuzero_from", "post", "judges", "group",
               "command", "headline"}
GROUP_KEYS = {"envs", "seeds", "variants", "config", "overrides", "suffix", "judge_eps", "weights"}
HEADLINES = ("robust", "evals", "reports", "table", "none")
# [judges.protocols]: `rz_train robustness` with seen/transfer attackers and the adaptive portfolio.
PROTOCOL_KEYS = {"eps", "ppo_seeds", "ppo_settings", "corners", "corner_episodes", "transfer"}


class ManifestError(Exception):
    pass


def num(x) -> str:
    """A number as the command line gets it: 0.2, 0.075, 50000."""
    return str(x) if isinstance(x, int) else repr(float(x))


def rel(path: pathlib.Path, root: pathlib.Path) -> str:
    """PATH as the commands see it: relative to ROOT when inside it."""
    try:
        return str(path.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


@dataclasses.dataclass
class Run:
    family: "Family"
    env: str
    seed: int
    variant: str  # as written: robustzero/cl
    algo: str
    ablation: str | None
    name: str  # robustzero-cl-refresh
    config: str | None  # overlay passed as --config (written by the driver for inline overrides)
    overrides: dict | None
    judge_eps: list | None = None  # [judges.protocols]: the group's budgets after the family's eps
    weights: bool = True  # its agent's weights are committed beside the report (else results/.gitignore drops them)

    @property
    def run_name(self) -> str:
        return f"{self.name}_{self.env}_seed{self.seed}"

    @property
    def key(self) -> str:
        return f"{self.family.name}/{self.run_name}"

    @property
    def steps(self) -> int:
        return self.family.steps

    @property
    def eps(self) -> float:
        return self.family.eps[self.env]

    @property
    def rep(self) -> str:
        return f"{self.family.out}/{self.run_name}"

    @property
    def attacked(self) -> bool:
        return self.algo in ATTACKED

    @property
    def attacker_dir(self) -> str:
        return f"{self.family.runs}/attacker_{self.env}_seed{self.seed}_eps{num(self.eps)}"

    def own_dir(self) -> str:
        return f"{self.family.runs}/{self.run_name}"

    @property
    def protocols(self) -> bool:
        return self.family.judge.get("kind") == "protocols"

    @property
    def budgets(self) -> list:
        """[judges.protocols]: every budget judged, the family's eps first."""
        if self.judge_eps is not None:
            return [self.eps] + self.judge_eps
        return self.family.judge["budgets"][self.env]

    def transfer_seed(self) -> int | None:
        """[judges.protocols]: the seed whose training attacker is RUN's transfer attacker; None
        without transfer or another seed. The family's S-MuZero seeds of RUN's env, sorted, are
        paired (1st with 2nd, 3rd with 4th, ...) and the odd one out takes the first: adding seeds
        leaves every judged pair's transfer attacker as it was (seeds 0, 1: each other's)."""
        if not self.protocols or not self.family.judge["transfer"]:
            return None
        seeds = sorted({r.seed for r in self.family.members if r.algo == "smuzero" and r.env == self.env})
        if self.seed not in seeds or len(seeds) < 2:
            return None
        partner = seeds.index(self.seed) ^ 1
        return seeds[partner] if partner < len(seeds) else seeds[0]

    def attacker_of(self, seed: int) -> str:
        return f"{self.family.runs}/attacker_{self.env}_seed{seed}_eps{num(self.eps)}"


@dataclasses.dataclass
class Family:
    name: str
    manifest: str  # relative to root
    out: str
    kind: str
    about: str = ""
    runs: str = ""
    steps: int = 0
    eps: dict = dataclasses.field(default_factory=dict)
    attacker: list = dataclasses.field(default_factory=list)
    smuzero_from: str | None = None
    post: list = dataclasses.field(default_factory=list)
    judge: dict = dataclasses.field(default_factory=dict)
    command: str = ""
    headline: str = "robust"
    members: list = dataclasses.field(default_factory=list)  # Runs

    def find(self, name: str, env: str, seed: int) -> Run | None:
        return next((r for r in self.members if (r.name, r.env, r.seed) == (name, env, seed)), None)

    @property
    def envs(self) -> list:
        return sorted({r.env for r in self.members})


class Catalogue:
    """The families of one results folder, loaded on demand by name."""

    def __init__(self, root: pathlib.Path, results: pathlib.Path):
        self.root, self.results = root, results
        self.families: dict[str, Family] = {}

    def manifests(self) -> list[pathlib.Path]:
        return sorted(self.results.glob("*/manifest.toml"))

    def load_path(self, path: pathlib.Path) -> Family:
        name = path.parent.name
        if name in self.families:
            return self.families[name]
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise ManifestError(f"{path}: {e}") from e
        fam = parse_family(name, path, data, self.root)
        self.families[name] = fam
        return fam

    def get(self, name: str) -> Family:
        if name in self.families:
            return self.families[name]
        path = self.results / name / "manifest.toml"
        if not path.is_file():
            raise ManifestError(f"family {name}: no {rel(path, self.root)}")
        return self.load_path(path)

    def source_of(self, run: Run, seed: int | None = None) -> Run:
        """The S-MuZero run whose PPO judge is RUN's training attacker (or seed SEED's)."""
        seed = run.seed if seed is None else seed
        for name in run.family.attacker:
            fam = run.family if name == "self" else self.get(name)
            src = fam.find("smuzero", run.env, seed)
            if src is not None:
                if abs(src.eps - run.eps) > 1e-12:
                    raise ManifestError(
                        f"{run.key}: its training attacker would be {src.key}'s PPO judge, trained at eps "
                        f"{num(src.eps)}, not the eps {num(run.eps)} it trains under")
                return src
        raise ManifestError(f"{run.key}: no family of attacker = {run.family.attacker} has smuzero "
                            f"{run.env} seed {seed}, whose PPO judge would be its training attacker")

    def check(self, fams: list[Family]) -> None:
        """Every attacked run has a source; no run folder or report is planned twice."""
        seen: dict = {}
        for fam in list(fams):
            for run in fam.members:
                if run.attacked:
                    self.source_of(run)
        for fam in self.families.values():
            for run in fam.members:
                for path in {run.rep, run.own_dir()}:
                    if path in seen and seen[path] is not run:
                        raise ManifestError(f"{run.key} and {seen[path].key} both write {path}")
                    seen[path] = run


def protocol_judge(where: str, judge: dict, kind: str, eps: dict) -> dict:
    """The [judges.protocols] settings: every env's budgets (the family's eps first) and the
    portfolio; {} for [judges.robustness]."""
    if kind != "protocols":
        return {}
    budgets = {}
    for env, e in eps.items():
        extra = [float(x) for x in judge.get("eps", {}).get(env, [])]
        if any(abs(x - e) < 1e-12 for x in extra):
            raise ManifestError(f"{where}: [judges.protocols] eps for {env} repeats the family's eps {num(e)}")
        budgets[env] = [e] + extra
    settings = list(judge.get("ppo_settings", ["default", "entropy"]))
    if "default" not in settings or set(settings) - {"default", "entropy"}:
        raise ManifestError(f"{where}: ppo_settings are default (required: it makes the training attacker) "
                            f"and entropy, got {settings}")
    return {"budgets": budgets, "ppo_seeds": int(judge.get("ppo_seeds", 3)), "ppo_settings": settings,
            "corners": int(judge.get("corners", 64)), "corner_episodes": int(judge.get("corner_episodes", 5)),
            "transfer": bool(judge.get("transfer", True))}


def parse_family(name: str, path: pathlib.Path, data: dict, root: pathlib.Path) -> Family:
    where = rel(path, root)
    unknown = set(data) - FAMILY_KEYS
    if unknown:
        raise ManifestError(f"{where}: unknown keys {sorted(unknown)}")
    kind = data.get("kind", "robust")
    out = rel(path.parent, root)
    if kind == "script":
        headline = data.get("headline", "none")
        if headline not in HEADLINES or "command" not in data:
            raise ManifestError(f"{where}: a script family needs command and a headline in {HEADLINES}")
        return Family(name, where, out, kind, about=data.get("about", ""), command=data["command"],
                      headline=headline)
    if kind != "robust":
        raise ManifestError(f"{where}: kind must be robust or script, got {kind!r}")
    for key in ("runs", "steps", "eps", "judges", "group"):
        if key not in data:
            raise ManifestError(f"{where}: missing {key}")
    judges = data["judges"]
    if len(judges) != 1 or set(judges) - {"robustness", "protocols"}:
        raise ManifestError(f"{where}: judges must be exactly one of [judges.robustness] or "
                            f"[judges.protocols], got {sorted(judges)}")
    judge_kind = next(iter(judges))
    judge = judges[judge_kind]
    allowed = {"episodes", "seed", "adv_steps"} | (PROTOCOL_KEYS if judge_kind == "protocols" else set())
    if set(judge) - allowed or "adv_steps" not in judge:
        raise ManifestError(f"{where}: [judges.{judge_kind}] takes adv_steps and optionally "
                            f"{', '.join(sorted(allowed - {'adv_steps'}))}")
    attacker = data.get("attacker", "self")
    attacker = [attacker] if isinstance(attacker, str) else list(attacker)
    post = list(data.get("post", POST))
    if set(post) - set(POST):
        raise ManifestError(f"{where}: post steps are {POST}, got {post}")
    fam = Family(name, where, out, kind, about=data.get("about", ""), runs=data["runs"], steps=int(data["steps"]),
                 eps=dict(data["eps"]), attacker=attacker, smuzero_from=data.get("smuzero_from") or None,
                 post=post, judge={"kind": judge_kind, "episodes": int(judge.get("episodes", 50)),
                                   "seed": int(judge.get("seed", 12345)), "adv_steps": dict(judge["adv_steps"]),
                                   **protocol_judge(where, judge, judge_kind, dict(data["eps"]))},
                 command=data.get("command", f"python3 scripts/experiments.py run {where}"), headline="robust")
    for i, group in enumerate(data["group"]):
        gwhere = f"{where} group {i + 1}"
        if set(group) - GROUP_KEYS or not {"envs", "seeds", "variants"} <= set(group):
            raise ManifestError(f"{gwhere}: takes envs, seeds, variants and optionally config, overrides, suffix, "
                                "judge_eps, weights")
        if not isinstance(group.get("weights", True), bool):
            raise ManifestError(f"{gwhere}: weights is true or false")
        suffix = group.get("suffix", "")
        judge_eps = group.get("judge_eps")
        if judge_eps is not None:
            if fam.judge["kind"] != "protocols":
                raise ManifestError(f"{gwhere}: judge_eps needs [judges.protocols]")
            judge_eps = [float(x) for x in judge_eps]
            if any(abs(x - e) < 1e-12 for x in judge_eps for e in fam.eps.values()):
                raise ManifestError(f"{gwhere}: judge_eps repeats the family's eps")
        for env in group["envs"]:
            if env not in ENVS:
                raise ManifestError(f"{gwhere}: unknown env {env!r}")
            if env not in fam.eps:
                raise ManifestError(f"{where}: eps has no value for {env}")
            if env not in fam.judge["adv_steps"]:
                raise ManifestError(f"{where}: [judges.robustness] adv_steps has no value for {env}")
            for seed in group["seeds"]:
                for variant in group["variants"]:
                    algo, _, ablation = variant.partition("/")
                    ablation = ablation or None
                    if algo not in ALGOS or (ablation and (algo != "robustzero" or ablation not in ABLATIONS)):
                        raise ManifestError(f"{gwhere}: unknown variant {variant!r}")
                    if algo == "smuzero" and (suffix or "config" in group or "overrides" in group):
                        raise ManifestError(f"{gwhere}: smuzero takes no config, overrides or suffix "
                                            "(it is the plain recipe every attacker is trained against)")
                    rname = "smuzero" if algo == "smuzero" else f"{algo}{'-' + ablation if ablation else ''}{suffix}"
                    run = Run(fam, env, int(seed), variant, algo, ablation, rname, group.get("config"),
                              group.get("overrides"), judge_eps, group.get("weights", True))
                    if fam.find(run.name, env, run.seed):
                        raise ManifestError(f"{gwhere}: {run.run_name} twice")
                    fam.members.append(run)
    return fam


# ----------------------------------------------------------------------------------- planning


def read_json(path: pathlib.Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def env_steps_of(run_dir: pathlib.Path) -> int | None:
    state = read_json(run_dir / "checkpoint" / "state.json")
    return state.get("env_steps") if isinstance(state, dict) else None


def finished(run_dir: pathlib.Path, steps: int) -> bool:
    return env_steps_of(run_dir) == steps


def resumable(run_dir: pathlib.Path, steps: int) -> bool:
    """An unfinished checkpoint of a run of this budget (its config.json says so)."""
    done, config = env_steps_of(run_dir), read_json(run_dir / "config.json")
    return done is not None and done < steps and isinstance(config, dict) and config.get("env_steps") == steps


def report_complete(rep: pathlib.Path) -> bool:
    return all((rep / f).is_file() for f in ("report.json", "train_metrics.jsonl", "train_config.json"))


def same_attacker(judge: pathlib.Path, src: Run) -> str | None:
    """None when JUDGE (an adversary folder) is the PPO adversary SRC's judge settings make: the
    PPO rounds its budget up to whole rollouts of its saved num_envs x rollout_steps. Else why not."""
    meta = read_json(judge / "adversary.json")
    if not isinstance(meta, dict) or not (judge / "actor.bpk").is_file():
        return f"{judge} holds no adversary (adversary.json and actor.bpk)"
    steps = src.family.judge["adv_steps"][src.env]
    try:
        rollout = meta["config"]["ppo"]["num_envs"] * meta["config"]["ppo"]["rollout_steps"]
        wrong = [k for k, ok in (
            ("algo", meta["algo"] == "ppo"), ("env", meta["env"] == src.env), ("seed", meta["seed"] == src.seed),
            ("eps", abs(meta["eps"] - src.eps) < 1e-9), ("env_steps", steps <= meta["env_steps"] < steps + rollout),
            ("victim", pathlib.PurePath(meta["victim"]).name == src.run_name),
            ("victim_env_steps", meta["victim_env_steps"] == src.steps)) if not ok]
    except (KeyError, TypeError) as e:
        return f"{judge}/adversary.json lacks {e}"
    return f"{judge}/adversary.json differs from {src.key}'s settings in {', '.join(wrong)}" if wrong else None


@dataclasses.dataclass
class Job:
    run: Run
    state: str  # train | resume | judge
    run_dir: str
    deps: list = dataclasses.field(default_factory=list)  # Jobs whose reports this one waits for
    source: Run | None = None  # the S-MuZero whose judge is copied as the training attacker
    copies: list = dataclasses.field(default_factory=list)  # (attacker folder, source) the judge reads
    added: bool = False  # not selected, needed as a training attacker
    status: str = "pending"  # pending | running | done | failed
    why: str = ""
    proc: subprocess.Popen | None = None
    steps: list = dataclasses.field(default_factory=list)
    log: object = None
    started: float = 0.0
    cmd_started: float = 0.0


class Planner:
    """The jobs for a selection of runs: FORCED (keys) are judged again even when complete."""

    def __init__(self, cat: Catalogue, forced: set | None = None):
        self.cat, self.forced, self.root = cat, forced or set(), cat.root
        self.jobs: dict[str, Job] = {}

    def path(self, p: str) -> pathlib.Path:
        return self.root / p

    def run_dir(self, run: Run) -> str:
        if run.algo == "smuzero" and run.family.smuzero_from:
            core = f"{run.family.smuzero_from}/{run.run_name}"
            if finished(self.path(core), run.steps):
                return core
        return run.own_dir()

    def state(self, run: Run) -> tuple[str, str]:
        """(done | judge | resume | train, the run folder)."""
        run_dir = self.run_dir(run)
        if run.key not in self.forced and report_complete(self.path(run.rep)):
            return "done", run_dir
        if finished(self.path(run_dir), run.steps):
            return "judge", run_dir
        if resumable(self.path(run_dir), run.steps):
            return "resume", run_dir
        return "train", run_dir

    def needs_attacker(self, run: Run, state: str) -> bool:
        """RUN trains (or resumes) under the training attacker and RUNS has none yet."""
        return (run.attacked and state in ("train", "resume")
                and not (self.path(run.attacker_dir) / "adversary.json").is_file())

    def plan(self, runs: list[Run]) -> list[Job]:
        """The jobs of RUNS and of the training attackers they wait for, in start order."""
        for run in runs:
            self.add(run)
        chosen = {r.key for r in runs}
        for job in self.jobs.values():
            job.added = job.run.key not in chosen
        return self.order()

    def add(self, run: Run) -> Job | None:
        if run.key in self.jobs:
            return self.jobs[run.key]
        state, run_dir = self.state(run)
        if state == "done":
            return None
        job = Job(run, state, run_dir)
        self.jobs[run.key] = job
        if self.needs_attacker(run, state):
            job.source = self.cat.source_of(run)
            dep = self.add(job.source)
            if dep is not None:
                job.deps.append(dep)
        for dest, src in self.judge_attackers(run):
            if (self.path(dest) / "adversary.json").is_file() or (job.source is not None and dest == run.attacker_dir):
                continue
            job.copies.append((dest, src))
            dep = self.add(src)
            if dep is not None and dep not in job.deps:
                job.deps.append(dep)
        return job

    def judge_attackers(self, run: Run) -> list:
        """[judges.protocols]: the (attacker folder, source S-MuZero) pairs RUN's judge reads: its
        seed's training attacker (--seen) and the transfer seed's (--transfer). None for S-MuZero:
        its judge trains the training attacker (its adaptive ppo-default-s<seed>), and reading
        another seed's would make two S-MuZero judges wait for each other."""
        if not run.protocols or run.algo == "smuzero":
            return []
        out = [(run.attacker_dir, self.cat.source_of(run))]
        t = run.transfer_seed()
        if t is not None:
            out.append((run.attacker_of(t), self.cat.source_of(run, t)))
        return out

    def order(self) -> list[Job]:
        """Sources of waiting agents first, then the attacked (longest) agents, then the rest."""
        jobs = list(self.jobs.values())
        needed = {d.run.key for j in jobs for d in j.deps}
        return sorted(jobs, key=lambda j: (j.run.key not in needed, not j.run.attacked))


def select(fams: list[Family], selectors: list[str]) -> list[Run]:
    runs = [r for f in fams for r in f.members]
    if not selectors:
        return runs
    parsed = []
    for sel in selectors:
        if "=" not in sel:
            parsed.append({"family": sel})
            continue
        d = {}
        for part in sel.split(","):
            key, _, value = part.partition("=")
            if key not in ("family", "env", "seed", "variant", "name"):
                raise ManifestError(f"--only {sel}: unknown key {key!r}")
            d[key] = value
        parsed.append(d)

    def match(r: Run, d: dict) -> bool:
        return all({"family": r.family.name, "env": r.env, "seed": str(r.seed), "name": r.run_name}.get(k, None) == v
                   if k != "variant" else v in (r.name, r.variant) for k, v in d.items())

    return [r for r in runs if any(match(r, d) for d in parsed)]


# ------------------------------------------------------------------------------------ commands


def overlay_path(run: Run, root: pathlib.Path, write: bool = True) -> str | None:
    """The --config file: the group's config, or (with inline overrides) that merged with them into
    RUNS/overlays/<hash>.json, written by the driver."""
    if not run.overrides:
        return run.config
    base = json.loads((root / run.config).read_text()) if run.config else {}

    def merge(a: dict, b: dict) -> dict:
        out = dict(a)
        for k, v in b.items():
            out[k] = merge(out.get(k, {}), v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        return out

    text = json.dumps(merge(base, run.overrides), sort_keys=True)
    path = f"{run.family.runs}/overlays/{hashlib.sha256(text.encode()).hexdigest()[:12]}.json"
    if write and not (root / path).is_file():
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text(text + "\n")
    return path


def train_argv(run: Run, run_dir: str, attacker: str | None, config: str | None) -> list[str]:
    if run.algo == "smuzero":
        return ["train", "--env", run.env, "--algo", "smuzero", "--env-steps", str(run.steps),
                "--seed", str(run.seed), "--out", run_dir]
    args = ["train", "--env", run.env, "--algo", run.algo, "--env-steps", str(run.steps), "--seed", str(run.seed),
            "--eps", num(run.eps), "--out", run_dir]
    if run.ablation:
        args += ["--ablation", run.ablation]
    if run.algo != "smuzero-random":
        args += ["--adversary", f"ppo:{attacker}"]
    if config:
        args += ["--config", config]
    return args


def resume_argv(run: Run, run_dir: str, attacker: str | None) -> list[str]:
    args = ["train", "--resume", run_dir]
    if run.algo not in ("smuzero", "smuzero-random"):
        args += ["--adversary", f"ppo:{attacker}"]
    return args


def judge_argv(run: Run, run_dir: str) -> list[str]:
    j = run.family.judge
    if not run.protocols:
        # The former protocol: one PPO (worst case), DDPG, mad, uniform, gaussian at one eps.
        return ["robustness", "--checkpoint", run_dir, "--eps", num(run.eps), "--out", run.rep,
                "--episodes", str(j["episodes"]), "--adv-steps", str(j["adv_steps"][run.env]),
                "--seed", str(j["seed"]), "--adv-seed", str(run.seed), "--ppo-seeds", "1",
                "--ppo-settings", "default", "--corners", "0"]
    args = ["robustness", "--checkpoint", run_dir, "--eps", ",".join(num(e) for e in run.budgets),
            "--out", run.rep, "--episodes", str(j["episodes"]), "--adv-steps", str(j["adv_steps"][run.env]),
            "--seed", str(j["seed"]), "--adv-seed", str(run.seed), "--ppo-seeds", str(j["ppo_seeds"]),
            "--ppo-settings", ",".join(j["ppo_settings"]), "--corners", str(j["corners"]),
            "--corner-episodes", str(j["corner_episodes"])]
    if run.algo != "smuzero":
        args += ["--seen", run.attacker_dir]
        t = run.transfer_seed()
        if t is not None:
            args += ["--transfer", run.attacker_of(t)]
    return args


AGENT_FILES = ("model.bpk", "consistency.bpk", "state.json", "obs_norm.json")


def export_agent(run_dir: pathlib.Path, dest: pathlib.Path) -> None:
    """What evaluating RUN_DIR's agent needs (config.json and the checkpoint's weights, counters
    and normaliser, as scripts/export_asset.sh copies): a few hundred kB, no optimiser or replay."""
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "checkpoint").mkdir(parents=True)
    shutil.copy2(run_dir / "config.json", tmp / "config.json")
    for f in AGENT_FILES:
        if (run_dir / "checkpoint" / f).is_file():
            shutil.copy2(run_dir / "checkpoint" / f, tmp / "checkpoint" / f)
    shutil.rmtree(dest, ignore_errors=True)
    os.rename(tmp, dest)


def judge_attacker_dir(src: Run, root: pathlib.Path) -> str:
    """Where SRC's (an S-MuZero's) judge leaves the PPO adversary that is the training attacker."""
    old = f"{src.rep}/adversary_ppo"  # format-1 reports (before issue 28)
    if not src.protocols and (root / old).is_dir():
        return old
    return f"{src.rep}/eps{num(src.eps)}/adversaries/ppo-default-s{src.seed}"


class Driver:
    def __init__(self, cat: Catalogue, planner: Planner, jobs: int, bin_path: pathlib.Path, dry_run: bool = False):
        self.cat, self.planner, self.n, self.bin, self.dry = cat, planner, jobs, bin_path, dry_run
        self.root = cat.root
        self.stop = False

    def say(self, msg: str) -> None:
        print(f"{datetime.datetime.now():%H:%M:%S} {msg}", flush=True)

    def steps(self, job: Job) -> list:
        """The job's steps: ("cmd", argv) run by rz_train, or ("py", label, function)."""
        run, steps = job.run, []
        config = (overlay_path(run, self.root, write=not self.dry)
                  if job.state == "train" and run.algo != "smuzero" else None)
        attacker = run.attacker_dir if run.algo not in ("smuzero", "smuzero-random") else None
        if job.source is not None:
            steps.append(("py", f"training attacker {run.attacker_dir}", lambda: self.copy_attacker(job)))
        for dest, src in job.copies:
            steps.append(("py", f"judge's attacker {dest}", lambda d=dest, s=src: self.copy_attacker(job, d, s)))
        if job.state == "train":
            steps.append(("py", f"fresh {job.run_dir}", lambda: shutil.rmtree(self.root / job.run_dir, ignore_errors=True)))
            steps.append(("cmd", train_argv(run, job.run_dir, attacker, config)))
        elif job.state == "resume":
            steps.append(("cmd", resume_argv(run, job.run_dir, attacker)))
        steps.append(("cmd", judge_argv(run, job.run_dir)))
        steps.append(("py", f"copy {job.run_dir} metrics and config to {run.rep}", lambda: self.copy_outputs(job)))
        return steps

    def copy_attacker(self, job: Job, dest_dir: str | None = None, src: Run | None = None) -> None:
        """The source's PPO judge into RUNS/attacker_..., copied aside and renamed into place."""
        run, src = job.run, src or job.source
        dest_dir = dest_dir or run.attacker_dir
        dest = self.root / dest_dir
        if (dest / "adversary.json").is_file():
            return
        judge = self.root / judge_attacker_dir(src, self.root)
        why = same_attacker(judge, src)
        if why:
            raise RuntimeError(f"no reusable training attacker: {why}")
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = pathlib.Path(tempfile.mkdtemp(prefix=dest.name + ".", dir=dest.parent))
        for f in ("actor.bpk", "adversary.json"):
            shutil.copy2(judge / f, tmp / f)
        if dest.exists():  # a stale folder without adversary.json
            shutil.rmtree(dest)
        try:
            os.rename(tmp, dest)
        except OSError:  # another driver's whole copy got there first
            shutil.rmtree(tmp)
            if not (dest / "adversary.json").is_file():
                raise
        self.log(job, f"training attacker: {rel(judge, self.root)} -> {dest_dir}")

    def copy_outputs(self, job: Job) -> None:
        run_dir, rep = self.root / job.run_dir, self.root / job.run.rep
        shutil.copy2(run_dir / "metrics.jsonl", rep / "train_metrics.jsonl")
        shutil.copy2(run_dir / "config.json", rep / "train_config.json")
        # A refreshing run's attacker as it ended (PPO steps, refresh wall time, last victim return).
        refreshed = run_dir / "checkpoint" / "adversary" / "adversary.json"
        if refreshed.is_file():
            shutil.copy2(refreshed, rep / "refreshed_adversary.json")
        if job.run.protocols:  # the agent itself, so any later attack can re-judge it (issue 28)
            export_agent(run_dir, rep / "agent")
        for png in ("learning_curve.png", "robust_weights.png"):  # not committed (results/.gitignore)
            if (run_dir / png).is_file():
                shutil.copy2(run_dir / png, rep / png)

    def log_path(self, job: Job) -> pathlib.Path:
        return self.root / job.run.family.runs / "logs" / f"{job.run.run_name}.log"

    def log(self, job: Job, text: str) -> None:
        job.log.write(f"== {text}\n")
        job.log.flush()

    def start(self, job: Job) -> None:
        job.status, job.steps, job.started = "running", self.steps(job), time.monotonic()
        path = self.log_path(job)
        path.parent.mkdir(parents=True, exist_ok=True)
        job.log = open(path, "a")
        self.log(job, f"{datetime.datetime.now():%F %T} {job.run.key}: {job.state}")
        why = " (needed as a training attacker)" if job.added else ""
        self.say(f"start {job.run.key}: {job.state}{why} (log {rel(path, self.root)})")
        self.advance(job)

    def advance(self, job: Job) -> None:
        """Runs the job's next steps: Python ones here, until one rz_train command is started."""
        while job.steps:
            step = job.steps.pop(0)
            if step[0] == "py":
                try:
                    step[2]()
                except Exception as e:  # noqa: BLE001 (reported as the job's failure)
                    return self.finish(job, f"{step[1]}: {e}")
                continue
            argv = [str(self.bin)] + step[1]
            self.log(job, "$ rz_train " + " ".join(step[1]))
            try:
                job.proc = subprocess.Popen(argv, cwd=self.root, stdout=job.log, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL)
            except OSError as e:
                return self.finish(job, f"{argv[0]}: {e}")
            job.cmd_started = time.monotonic()
            return
        self.finish(job, None)

    def finish(self, job: Job, failure: str | None) -> None:
        job.proc = None
        wall = time.monotonic() - job.started
        if failure:
            job.status, job.why = "failed", failure
            self.log(job, f"FAILED: {failure}")
            self.say(f"FAILED {job.run.key}: {failure} (log {rel(self.log_path(job), self.root)})")
        else:
            job.status = "done"
            self.log(job, f"done in {wall:.0f} s")
            self.say(f"done {job.run.key} ({wall:.0f} s)")
        job.log.close()

    def poll(self, job: Job) -> None:
        rc = job.proc.poll()
        if rc is None:
            return
        self.log(job, f"exit {rc} after {time.monotonic() - job.cmd_started:.0f} s wall")
        if rc != 0:
            return self.finish(job, f"rz_train {job.proc.args[1]} exited {rc}")
        job.proc = None
        self.advance(job)

    def execute(self, order: list[Job], poll_s: float = 0.2) -> list[Job]:
        """Runs the jobs, up to N at once; returns the failed ones (unstarted dependants included)."""
        pending, running = list(order), []

        def on_signal(signum, _frame):
            self.stop = True
            for j in running:
                if j.proc is not None:
                    j.proc.terminate()

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            while pending or running:
                for job in list(pending):
                    failed = [d for d in job.deps if d.status == "failed"]
                    if failed:
                        pending.remove(job)
                        job.status = "failed"
                        job.why = f"not started: {', '.join(d.run.key for d in failed)} failed"
                        self.say(f"FAILED {job.run.key}: {job.why}")
                    elif (not self.stop and len(running) < self.n
                          and all(d.status == "done" for d in job.deps)):
                        pending.remove(job)
                        self.start(job)
                        if job.status == "running":
                            running.append(job)
                if self.stop and not running:
                    break
                if not running:
                    if pending:  # waiting for jobs outside the plan: cannot happen, but never spin
                        for job in pending:
                            job.status, job.why = "failed", "not started: its dependency never ran"
                    break
                time.sleep(poll_s)
                for job in list(running):
                    if job.proc is not None:
                        self.poll(job)
                    if job.status != "running":
                        running.remove(job)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
        if self.stop:
            for job in pending:
                job.status, job.why = "failed", "not started: interrupted"
        return [j for j in order if j.status == "failed"]


# ----------------------------------------------------------------------------------- summaries


def post_commands(fam: Family, py: str) -> list[list[str]]:
    """The family's post-processing commands, in order."""
    cmds = []
    envs = fam.envs
    for step in fam.post:
        if step == "reference_returns" and "cartpole" in envs:
            cmds.append([py, "scripts/cartpole_reference_returns.py", fam.out])
        elif step == "pendulum_failures" and "pendulum" in envs:
            cmds.append(["python3", "scripts/pendulum_failures.py", fam.out])
        elif step == "summarize":
            cmds.append([py, "scripts/summarize_robust.py", fam.out])
        elif step == "protocols":
            cmds.append([py, "scripts/summarize_protocols.py", fam.out])
    return cmds


def summarize(cat: Catalogue, fams: list[Family], dry_run: bool = False) -> int:
    py = str(rzenv.venv_python())
    if not dry_run and not os.access(py, os.X_OK):
        subprocess.run(["bash", "sim_bridge/setup_venv.sh"], cwd=cat.root, check=True)
    rc = 0
    for fam in fams:
        if fam.kind != "robust":
            continue
        if not any((cat.root / r.rep / "report.json").is_file() for r in fam.members):
            print(f"{fam.name}: no reports yet", flush=True)
            continue
        for argv in post_commands(fam, py):
            shown = " ".join(argv)
            print(f"== {shown}", flush=True)
            if dry_run:
                continue
            done = subprocess.run(argv, cwd=cat.root, stdout=subprocess.DEVNULL)
            if done.returncode != 0:
                print(f"FAILED ({done.returncode}): {shown}", file=sys.stderr, flush=True)
                rc = 1
                break
    if not dry_run:
        write_index(cat)
    return rc


def git(root: pathlib.Path, *args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def headline(fam: Family, folder: pathlib.Path) -> dict:
    """The numbers a reader looks for first, read from the committed JSON."""
    def rows(report: pathlib.Path) -> dict:
        r = read_json(report) or {}
        by = {x["scenario"]: x["mean"] for x in reports.legacy_rows(r)}
        return {k: round(by[s], 1) for k, s in (("natural", "natural"), ("worst", "worst-case"), ("random", "random"))
                if s in by}

    if fam.headline == "robust" and fam.judge.get("kind") == "protocols":
        summary = read_json(folder / "summary.json") or {}
        return {"what": "median over seeds of each agent's mean return per protocol (seen, transfer, adaptive, "
                        "single PPO, random) at each eps",
                **{env: {"unit": s["unit"], "separating_eps": (s.get("separating") or {}).get("eps"),
                         "natural": {a: round(c["median"], 1) for a, c in s["natural"].items()},
                         **{f"eps {e}": {a: {p: round(c[p]["median"], 1) for p in
                                             ("seen", "transfer", "adaptive", "single_ppo", "random") if p in c}
                                         for a, c in at.items()} for e, at in s["at"].items()}}
                   for env, s in sorted(summary.items())}}
    if fam.headline == "robust":
        import summarize_robust as sr

        summary = read_json(folder / "summary.json") or {}
        out = {}
        for env, cells in sorted(summary.items()):
            out[env] = {v: {"seeds": cells[v]["seeds"], **{k: round(cells[v][s]["median"], 1) for k, s in
                                                           (("natural", "natural"), ("worst", "worst-case"),
                                                            ("random", "random")) if s in cells[v]}}
                        for v in sr.ordered(cells)}
        return {"what": "median over seeds of each agent's mean return (natural, PPO worst case, uniform random)",
                **out}
    if fam.headline == "evals":
        # Per env and recipe (the run name without its seed): one recipe's seeds share a median.
        per: dict = {}
        for p in sorted(folder.glob("*_eval.json")):
            r = read_json(p) or {}
            if "env" in r and "mean" in r:
                recipe = p.name.removesuffix("_eval.json").rsplit("_seed", 1)[0]
                per.setdefault(r["env"], {}).setdefault(recipe, []).append(r["mean"])
        return {"what": "per env and recipe (run name without its seed): median over seeds of the greedy "
                        "evaluation's mean return",
                **{env: {k: round(statistics.median(v), 1) for k, v in sorted(rs.items())}
                   for env, rs in sorted(per.items())}}
    if fam.headline == "table":
        s = read_json(folder / "summary.json") or {}
        return {"what": s.get("what", "the rows of the family's summary.json table"), "rows": s.get("table", [])}
    if fam.headline == "reports":
        return {"what": "mean return per report (natural, PPO worst case, uniform random)",
                **{rel(p.parent, folder): rows(p) for p in sorted(folder.rglob("report.json"))}}
    return {}


def index_entry(cat: Catalogue, fam: Family) -> dict:
    folder = cat.root / fam.out
    # The family's data: its JSON files (plots and pages are derived from them).
    spec = [f":(glob){fam.out}/**/*.json", f":(glob){fam.out}/**/*.jsonl"]
    log = git(cat.root, "log", "-1", "--format=%H %cs", "--", *spec)
    commit, _, date = log.partition(" ")
    dirty = bool(git(cat.root, "status", "--porcelain", "--", *spec))
    return {"name": fam.name, "folder": fam.out, "manifest": fam.manifest, "kind": fam.kind,
            "about": fam.about, "command": fam.command, "commit": commit or None, "date": date or None,
            "uncommitted_changes": dirty, "headline": headline(fam, folder)}


def compact(text: str) -> str:
    """json.dumps(indent=1) with lists of plain values on one line."""
    return re.sub(r"\[\s+([^\[\]{}]*?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text)


def write_index(cat: Catalogue) -> pathlib.Path:
    """results/index.json, and the generated answers table of results/README.md."""
    fams = [cat.load_path(p) for p in cat.manifests()]
    index = {"generated_by": "python3 scripts/experiments.py index",
             "note": "commit/date: the last commit that changed the family's JSON files",
             "families": [index_entry(cat, f) for f in fams]}
    path = cat.results / "index.json"
    path.write_text(compact(json.dumps(index, indent=1, ensure_ascii=False)) + "\n")
    readme = cat.results / "README.md"
    if readme.is_file():
        text = readme.read_text()
        if ANSWERS_BEGIN in text and ANSWERS_END in text:
            head, rest = text.split(ANSWERS_BEGIN, 1)
            _, tail = rest.split(ANSWERS_END, 1)
            text = head + ANSWERS_BEGIN + "\n" + "\n".join(answers(cat, fams)) + "\n" + ANSWERS_END + tail
        if PROTOCOLS_BEGIN in text and PROTOCOLS_END in text:
            head, rest = text.split(PROTOCOLS_BEGIN, 1)
            _, tail = rest.split(PROTOCOLS_END, 1)
            text = head + PROTOCOLS_BEGIN + "\n" + "\n".join(protocol_answers(cat, fams)) + "\n" + PROTOCOLS_END + tail
        readme.write_text(text)
    return path


ANSWERS_BEGIN = "<!-- answers: generated by `python3 scripts/experiments.py index` from the summary.json files -->"
ANSWERS_END = "<!-- /answers -->"
PROTOCOLS_BEGIN = "<!-- protocols: generated by `python3 scripts/experiments.py index` from the summary.json files -->"
PROTOCOLS_END = "<!-- /protocols -->"
TASKS = {"cartpole": "CartPole", "pendulum": "Pendulum"}
SHORT = {"smuzero": "S", "smuzero-worst": "S-worst", "smuzero-random": "S-rand", "smuzero-worst-refresh": "S-worst-rf"}
CLAIMS = (("robustzero", "RobustZero", []), ("robustzero-refresh", "RobustZero-refresh", ["smuzero-worst-refresh"]))


def verdict(cells: dict, agent: str, extra: list, sc: str) -> dict | None:
    """summarize_robust.py's ordering check: the agent's median above every baseline's median (on
    the seeds they all have), and by seed (its worst seed above their best)."""
    import summarize_robust as sr

    rz = cells[agent].get(sc)
    others = {b: cells[b][sc] for b in sr.BASELINES + extra if b in cells and sc in cells[b]}
    if rz is None or not others:
        return None
    common = set(rz["seeds"]).intersection(*(o["seeds"] for o in others.values()))
    if not common:
        return None
    if any(set(c["seeds"]) != common for c in [rz, *others.values()]):
        rz, others = sr.on_seeds(rz, common), {b: sr.on_seeds(o, common) for b, o in others.items()}
    best = max(others, key=lambda b: others[b]["median"])
    return {"median": rz["median"], "best": best, "best_median": others[best]["median"], "seeds": len(common),
            "yes": all(rz["median"] > o["median"] for o in others.values()),
            "by_seed": all(rz["min"] > o["max"] for o in others.values()),
            "all_run": len(others) == len(sr.BASELINES + extra)}


def answers(cat: Catalogue, fams: list[Family]) -> list[str]:
    """One row per task, setting and robust agent: is it above every S-MuZero variant?"""
    rows = []
    for fam in fams:
        if fam.kind != "robust" or fam.judge.get("kind") == "protocols":
            continue
        summary = read_json(cat.root / fam.out / "summary.json") or {}
        for env, cells in summary.items():
            for agent, label, extra in CLAIMS:
                if agent not in cells:
                    continue
                v = {sc: verdict(cells, agent, extra, sc) for sc in ("worst-case", "random")}
                if not all(v.values()):
                    continue
                c = cells[agent]
                say = lambda x: ("yes (by seed)" if x["by_seed"] else "yes") if x["yes"] else "no"
                cell = lambda x: f"{x['median']:.1f} ({x['best_median']:.1f} {SHORT[x['best']]})"
                task = f"{TASKS[env]} ε {num(c['eps'][0])}, {c['env_steps'][0] // 1000}k"
                key = (env, c["env_steps"][0], -c["eps"][0], fam.name, agent)
                rows.append((key, f"| {task} | {label} | {v['worst-case']['seeds']} | {c['natural']['median']:.1f} | "
                                  f"{cell(v['worst-case'])} | {cell(v['random'])} | "
                                  f"{say(v['worst-case'])} / {say(v['random'])} | `{fam.out.removeprefix('results/')}/` |"))
    head = ["| task, budget | agent | seeds | natural | worst case (best baseline) | random (best baseline) "
            "| above all: worst / random | folder |", "|---|---|---|---|---|---|---|---|"]
    return head + [r for _, r in sorted(rows)]


def protocol_answers(cat: Catalogue, fams: list[Family]) -> list[str]:
    """[judges.protocols] families: per task and eps, is RobustZero above every S-MuZero variant
    under the seen, adaptive and random protocols (median over seeds; summarize_protocols.py)?"""
    rows = []
    for fam in fams:
        if fam.kind != "robust" or fam.judge.get("kind") != "protocols":
            continue
        summary = read_json(cat.root / fam.out / "summary.json") or {}
        for env, s in sorted(summary.items()):
            for e in s["budgets"]:
                at, v = s["at"][str(e)], s["verdicts"][str(e)]
                if not any(p in at.get("robustzero", {}) for p in ("seen", "adaptive", "random")):
                    continue
                def cell(p: str) -> str:
                    x = v.get(p)
                    if not x:
                        return "–"
                    word = ("yes (by seed)" if x["by_seed"] else "yes") if x["yes"] else "no"
                    return f"{word}: {x['median']:.1f} vs {x['best_median']:.1f} {SHORT[x['best']]}"
                seeds = len(s["natural"]["robustzero"]["seeds"])
                sep = " (separating)" if (s.get("separating") or {}).get("eps") == e else ""
                rows.append(f"| {TASKS.get(env, env)} ε {num(e)}{sep} {s['unit']} | {seeds} | "
                            f"{s['natural']['robustzero']['median']:.1f} | {cell('seen')} | {cell('adaptive')} | "
                            f"{cell('random')} | `{fam.out.removeprefix('results/')}/` |")
    head = ["| task, ε | seeds | RobustZero natural | seen: above all? | adaptive: above all? | random: above all? "
            "| folder |", "|---|---|---|---|---|---|---|"]
    return head + rows


# ------------------------------------------------------------------------------------- verify


def verify(cat: Catalogue, fam: Family, run_name: str, lines: int, bin_path: pathlib.Path) -> int:
    run = next((r for r in fam.members if r.run_name == run_name), None)
    if run is None:
        print(f"{fam.name} has no run {run_name}", file=sys.stderr)
        return 2
    committed = cat.root / run.rep / "train_metrics.jsonl"
    attacker = None
    if run.algo not in ("smuzero", "smuzero-random"):
        src = cat.source_of(run)
        attacker = judge_attacker_dir(src, cat.root)
        why = same_attacker(cat.root / attacker, src)
        if why:
            print(why, file=sys.stderr)
            return 2
    if not committed.is_file():
        print(f"need {rel(committed, cat.root)}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as work:
        out = pathlib.Path(work) / "run"
        argv = train_argv(run, str(out), attacker, overlay_path(run, cat.root))
        print("$ rz_train " + " ".join(argv), flush=True)
        with open(pathlib.Path(work) / "log", "w") as log:
            proc = subprocess.Popen([str(bin_path)] + argv, cwd=cat.root, stdout=log, stderr=subprocess.STDOUT)
            try:
                def logged() -> int:
                    m = out / "metrics.jsonl"
                    return len(m.read_text().splitlines()) if m.is_file() else 0
                while logged() < lines:
                    if proc.poll() is not None:
                        break
                    time.sleep(1)
            finally:
                if proc.poll() is None:
                    proc.terminate()
                    proc.wait()

        def first(path: pathlib.Path) -> list:
            rows = []
            for line in path.read_text().splitlines()[:lines] if path.is_file() else []:
                d = json.loads(line)
                d.pop("wall_s", None)
                d.pop("timing", None)
                rows.append(d)
            return rows

        old, new = first(committed), first(out / "metrics.jsonl")
        if len(new) < lines:
            print((pathlib.Path(work) / "log").read_text()[-3000:], file=sys.stderr)
            print(f"the retrained run wrote {len(new)} of {lines} metrics lines", file=sys.stderr)
            return 2
    for i, (x, y) in enumerate(zip(old, new)):
        print(f"line {i + 1} (env_steps {x.get('env_steps')}): {'identical' if x == y else 'DIFFERENT'}")
    return 0 if old == new else 1


# ---------------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--root", type=pathlib.Path, default=rzenv.REPO,
                    help="where the commands run and relative paths start (default: the repository)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("run", "status", "summarize"):
        p = sub.add_parser(name)
        p.add_argument("manifests", nargs="*", type=pathlib.Path)
        p.add_argument("--only", action="append", default=[], metavar="SEL")
        if name == "run":
            p.add_argument("--jobs", type=int, default=1)
            p.add_argument("--force", action="store_true", help="judge selected runs again")
            p.add_argument("--dry-run", action="store_true", help="print the jobs' steps, run nothing")
            p.add_argument("--no-summary", action="store_true")
            p.add_argument("--skip-build", action="store_true", default=bool(os.environ.get("SKIP_BUILD")))
        if name == "status":
            p.add_argument("--all", action="store_true", help="list done runs too")
        if name == "summarize":
            p.add_argument("--dry-run", action="store_true")
    p = sub.add_parser("verify")
    p.add_argument("manifest", type=pathlib.Path)
    p.add_argument("run")
    p.add_argument("--lines", type=int, default=2)
    sub.add_parser("index")
    a = ap.parse_args(argv)
    root = a.root.resolve()
    cat = Catalogue(root, root / "results")
    try:
        if a.cmd == "index":
            print(rel(write_index(cat), root))
            return 0
        if a.cmd == "verify":
            fam = cat.load_path((root / a.manifest) if not a.manifest.is_absolute() else a.manifest)
            cat.check([fam])
            return verify(cat, fam, a.run, a.lines, rzenv.rz_train())
        paths = [(root / m) if not m.is_absolute() else m for m in a.manifests] or cat.manifests()
        fams = [cat.load_path(p) for p in paths]
        if not a.manifests:
            fams = [f for f in fams if f.kind == "robust"]
        cat.check(fams)
        if a.cmd == "summarize":
            return summarize(cat, fams, a.dry_run)
        runs = select(fams, a.only)
        planner = Planner(cat, {r.key for r in runs} if a.cmd == "run" and a.force else set())
        if a.cmd == "status":
            return status(cat, planner, fams, runs, a.all)
        order = planner.plan(runs)
        if not order:
            print("nothing to do: every selected report is there", flush=True)
            return 0
        if a.dry_run:
            drv = Driver(cat, planner, a.jobs, rzenv.rz_train(), dry_run=True)
            for job in order:
                deps = f" after {', '.join(d.run.key for d in job.deps)}" if job.deps else ""
                print(f"{job.run.key}: {job.state}{deps}")
                for step in drv.steps(job):
                    print("  " + ("rz_train " + " ".join(step[1]) if step[0] == "cmd" else step[1]))
            return 0
        if not a.skip_build:
            subprocess.run(["cargo", "build", "-p", "rz_train", "-p", "rz_bags"], cwd=root, check=True)
        drv = Driver(cat, planner, max(1, a.jobs), rzenv.rz_train())
        failed = drv.execute(order)
        if failed:
            print("failed: " + " ".join(j.run.key for j in failed), file=sys.stderr)
            for j in failed:
                print(f"  {j.run.key}: {j.why}", file=sys.stderr)
            return 1
        if a.no_summary:
            return 0
        touched = {j.run.family.name: j.run.family for j in order}
        return summarize(cat, list(touched.values()))
    except ManifestError as e:
        print(f"manifest error: {e}", file=sys.stderr)
        return 2


def status(cat: Catalogue, planner: Planner, fams: list[Family], runs: list[Run], show_all: bool) -> int:
    chosen = {r.key for r in runs}
    for fam in fams:
        if fam.kind != "robust":
            print(f"{fam.name}: made by `{fam.command}` (not run by this driver)")
            continue
        states: dict = {}
        lines = []
        for run in fam.members:
            if run.key not in chosen:
                continue
            state, run_dir = planner.state(run)
            if planner.needs_attacker(run, state):
                src = cat.source_of(run)
                if planner.state(src)[0] != "done":
                    state += f" (after {src.key})"
            states[state.split()[0]] = states.get(state.split()[0], 0) + 1
            if show_all or state != "done":
                lines.append(f"  {run.run_name}: {state} ({run_dir})")
        if not states:
            continue
        counts = ", ".join(f"{n} {s}" for s, n in sorted(states.items()))
        print(f"{fam.name} ({fam.out}, {fam.manifest}): {counts}")
        if lines:
            print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
