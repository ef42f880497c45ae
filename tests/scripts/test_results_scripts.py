"""Unit tests of the results scripts' arithmetic (stdlib only): the ordering verdicts that
scripts/summarize_robust.py writes into results/*/README.md, its medians and median agent, and
scripts/compare_runs.py's shared-prefix count, and scripts/summarize_protocols.py's verdicts and
separating eps. Run: python3 -m unittest discover tests/scripts
"""

import json
import pathlib
import sys
import tempfile
import unittest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "scripts"))

import compare_runs  # noqa: E402
import reports  # noqa: E402
import summarize_defense as sd  # noqa: E402
import summarize_efficiency as se  # noqa: E402
import summarize_protocols as sp  # noqa: E402
import summarize_robust as sr  # noqa: E402


def write_report(out: pathlib.Path, variant: str, seed: int, worst: float, rand: float) -> None:
    d = out / f"{variant}_pendulum_seed{seed}"
    d.mkdir(parents=True)
    rows = [{"scenario": "natural", "mean": -170.0, "std": 5.0},
            {"scenario": "worst-case", "mean": worst, "std": 1.0},
            {"scenario": "random", "mean": rand, "std": 1.0}]
    (d / "report.json").write_text(json.dumps(
        {"rows": rows, "agent_env_steps": 50000, "eps": 0.2, "episodes": 50}))


class OrderingTest(unittest.TestCase):
    def summary(self, reports: dict) -> dict:
        """reports: {variant: [(worst, random) per seed]} -> summarise()'s pendulum cells."""
        with tempfile.TemporaryDirectory() as tmp:
            out = pathlib.Path(tmp)
            for variant, seeds in reports.items():
                for seed, (worst, rand) in enumerate(seeds):
                    write_report(out, variant, seed, worst, rand)
            return sr.summarise(sr.load(out))["pendulum"]

    def test_medians_spread_and_median_agent(self):
        cells = self.summary({"robustzero": [(-700.0, -200.0), (-900.0, -300.0), (-500.0, -100.0)]})
        w = cells["robustzero"]["worst-case"]
        self.assertEqual((w["median"], w["min"], w["max"]), (-700.0, -900.0, -500.0))
        self.assertEqual(cells["robustzero"]["median_agent_seed"], 0)

    def test_verdicts(self):
        cells = self.summary({
            # Median above every baseline in the worst case, but seed 1 below smuzero's best seed.
            "robustzero": [(-600.0, -250.0), (-950.0, -260.0), (-620.0, -240.0)],
            "smuzero": [(-900.0, -200.0), (-940.0, -210.0), (-930.0, -205.0)],
            "smuzero-worst": [(-1000.0, -800.0)] * 3,
            "smuzero-random": [(-850.0, -190.0)] * 3,
            # Every seed above every baseline seed in both scenarios.
            "robustzero-only-rc": [(-700.0, -150.0), (-720.0, -160.0), (-710.0, -170.0)],
        })
        lines = sr.ordering(cells)
        rz_worst = next(l for l in lines if l.startswith("- worst-case: RobustZero "))
        self.assertIn("**yes**", rz_worst)
        self.assertIn("by seed, its worst -950.0 above the baselines' best -850.0: no", rz_worst)
        rz_random = next(l for l in lines if l.startswith("- random: RobustZero "))
        self.assertIn("**NO**", rz_random)  # -250 is below smuzero-random's -190
        only_rc = [l for l in lines if "robustzero-only-rc" in l]
        self.assertEqual(len(only_rc), 2)
        for line in only_rc:
            self.assertIn("**yes**; by seed", line)
            self.assertTrue(line.endswith(": yes"), line)

    def test_missing_baseline_is_undecided_not_yes(self):
        cells = self.summary({"robustzero": [(-600.0, -150.0)], "smuzero": [(-900.0, -200.0)]})
        line = next(l for l in sr.ordering(cells) if l.startswith("- worst-case: RobustZero "))
        self.assertIn("undecided (smuzero-worst, smuzero-random not run)", line)
        self.assertTrue(line.endswith(": yes among those run"), line)

    def test_unequal_seed_sets_compare_on_common_seeds(self):
        # RobustZero has seeds 0-1 only. smuzero's seed 2 (-500), which RobustZero has no draw
        # against, lifts its 3-seed median to -620, above RobustZero's -650; on seeds 0-1 its
        # median is -670, below it. The verdict must come from seeds 0-1.
        cells = self.summary({
            "robustzero": [(-600.0, -150.0), (-700.0, -160.0)],
            "smuzero": [(-620.0, -200.0), (-720.0, -210.0), (-500.0, -900.0)],
            "smuzero-worst": [(-1000.0, -800.0)] * 3,
            "smuzero-random": [(-850.0, -190.0)] * 3,
        })
        self.assertEqual(cells["smuzero"]["worst-case"]["median"], -620.0)  # the table keeps 3 seeds
        lines = sr.ordering(cells)
        worst = next(l for l in lines if l.startswith("- worst-case (on seeds 0, 1: the ones they all have): "))
        self.assertIn("RobustZero -650.0 vs smuzero -670.0", worst)
        self.assertIn("**yes**", worst)  # on all of smuzero's seeds it would read NO (-650 < -620)
        self.assertIn("by seed, its worst -700.0 above the baselines' best -620.0: no", worst)
        rand = next(l for l in lines if l.startswith("- random (on seeds 0, 1"))
        self.assertIn("**yes**", rand)  # -155 above -205, -800 and -190 on seeds 0-1
        # With no seed in common there is nothing to compare.
        with tempfile.TemporaryDirectory() as tmp:
            out = pathlib.Path(tmp)
            write_report(out, "robustzero", 0, -600.0, -150.0)
            write_report(out, "smuzero", 1, -900.0, -200.0)
            cells = sr.summarise(sr.load(out))["pendulum"]
        self.assertIn("- worst-case: RobustZero: no seed that it and the baselines all have, undecided",
                      sr.ordering(cells))

    def test_no_robustzero(self):
        cells = self.summary({"smuzero": [(-900.0, -200.0)]})
        self.assertEqual(sr.ordering(cells), ["RobustZero has no report yet."])


class CompareRunsTest(unittest.TestCase):
    def test_same_prefix_ignores_wall_time_only(self):
        a = [{"env_steps": 5000, "eval_return": -300.0, "wall_s": 1.0},
             {"env_steps": 10000, "eval_return": -200.0, "wall_s": 2.0},
             {"env_steps": 15000, "eval_return": -180.0, "wall_s": 3.0}]
        b = [dict(a[0], wall_s=9.0), dict(a[1], wall_s=8.0), dict(a[2], eval_return=-181.0)]
        self.assertEqual(compare_runs.same_prefix(a, b), 2)
        self.assertEqual(compare_runs.same_prefix(a, a[:1]), 1)


if __name__ == "__main__":
    unittest.main()


def protocol_report(out: pathlib.Path, agent: str, seed: int, natural: float, cells: dict) -> None:
    """A format-2 report: cells {eps: (seen, adaptive rows {label: mean}, uniform)}."""
    d = out / f"{agent}_cartpole_seed{seed}"
    d.mkdir(parents=True)
    at = []
    for eps, (seen, adaptive, uniform) in cells.items():
        rows = [{"attack": k, "mean": v, "std": 1.0} for k, v in adaptive.items()]
        low = min(rows, key=lambda r: r["mean"])
        at.append({"eps": eps, "seen": [] if seen is None else [{"attack": "seen", "mean": seen, "std": 1.0}],
                   "transfer": [], "adaptive": rows,
                   "adaptive_worst": {"attack": low["attack"], "mean": low["mean"], "std": 1.0, "still_improving": False},
                   "random": [{"attack": "uniform", "mean": uniform, "std": 1.0}],
                   "random_worst": {"attack": "uniform", "mean": uniform, "std": 1.0, "still_improving": False}})
    (d / "report.json").write_text(json.dumps({"format": 2, "eps_unit": "raw", "agent_env_steps": 50000,
                                               "natural": {"attack": "none", "mean": natural, "std": 1.0},
                                               "at": at}))


class DefenseSummaryTest(unittest.TestCase):
    def test_defended_beside_undefended_and_the_bar(self):
        with tempfile.TemporaryDirectory() as tmp:
            src, out = pathlib.Path(tmp) / "src", pathlib.Path(tmp) / "out"
            src.mkdir()
            (src / "cartpole_reference_returns.json").write_text(json.dumps({"constant_action": {"mean": 10.0}}))
            for seed in (0, 1):
                protocol_report(src, "smuzero", seed, 300.0 + seed, {0.05: (None, {"ppo-default-s0": 100.0}, 290.0)})
                protocol_report(src, "smuzero-random", seed, 350.0, {0.05: (50.0, {"corner:+---": 110.0}, 300.0)})
                # The defended S-MuZero: its own report format, with the defended natural row.
                protocol_report(out, "smuzero", seed, 300.0 + seed, {0.05: (None, {"stealth:+---@1": 150.0 + seed,
                                                                                    "ppo-default-s0": 230.0}, 295.0)})
                d = out / f"smuzero_cartpole_seed{seed}"
                r = json.loads((d / "report.json").read_text())
                r["defense"] = "bias,drift=0.1,rho=0.99,noise=0.05"
                r["at"][0]["natural"] = {"attack": "none", "mean": 298.0, "overridden": None}
                d.rename(out / f"smuzero_cartpole_seed{seed}_filter")
                (out / f"smuzero_cartpole_seed{seed}_filter" / "report.json").write_text(json.dumps(r))
            # Two more undefended S-MuZero-random seeds, weak ones: they lower the bar over every seed
            # but not on the defended row's seeds 0-1.
            for seed in (2, 3):
                protocol_report(src, "smuzero-random", seed, 350.0, {0.05: (50.0, {"corner:+---": 20.0}, 300.0)})
            s = sd.summarise(out, src)
            (t,) = s["table"]
            self.assertEqual((t["agent"], t["seeds"]), ("smuzero", [0, 1]))
            self.assertEqual(t["adaptive_defended"], 150.5, "the stealth rows are the worst case")
            self.assertEqual(t["adaptive_undefended"], 100.0)
            self.assertEqual((t["natural_bare"], t["natural_defended"]), (300.5, 298.0))
            # Over every seed: floor 10 + 2 x (median(110, 110, 20, 20) = 65 - 10) = 120, which 150.5
            # passes. On seeds 0-1: 10 + 2 x (110 - 10) = 210, which it does not: like with like.
            self.assertEqual(s["bar"]["adaptive_needed"], 120.0)
            self.assertEqual(t["bar_on_its_seeds"]["adaptive_needed"], 210.0)
            self.assertFalse(t["meets_bar"])
            self.assertIn("| 150.5 | 210.0 | 298.0 | 285.5 | no |", sd.readme(s))
            # A row above its own seeds' bar meets it.
            for seed in (0, 1):
                f = out / f"smuzero_cartpole_seed{seed}_filter" / "report.json"
                f.write_text(f.read_text().replace(f'"stealth:+---@1", "mean": {150.0 + seed}',
                                                   f'"stealth:+---@1", "mean": {215.0 + seed}'))
            (t,) = sd.summarise(out, src)["table"]
            self.assertEqual(t["adaptive_defended"], 215.5)
            self.assertTrue(t["meets_bar"])


def train_run(out: pathlib.Path, name: str, evals: list, wall_per_line: float = 10.0) -> None:
    d = out / name
    d.mkdir(parents=True)
    cfg = {"updates_per_env_step": 1.0, "batch_size": 128, "min_replay_steps": 500,
           "reanalyse_steps_per_iteration": 0, "search": {"num_simulations": 8, "root": "gumbel"}}
    (d / "config.json").write_text(json.dumps(cfg))
    lines = [{"env_steps": 1000 * (i + 1), "updates": 100 * (i + 1), "wall_s": wall_per_line * (i + 1),
              "eval_return": e} for i, e in enumerate(evals)]
    (d / "metrics.jsonl").write_text("".join(json.dumps(l) + "\n" for l in lines))


class EfficiencySummaryTest(unittest.TestCase):
    def test_first_reach_and_medians_over_seeds(self):
        with tempfile.TemporaryDirectory() as tmp:
            out = pathlib.Path(tmp)
            train_run(out, "gumbel8_cartpole_seed0", [50, 210, 480, 300])
            train_run(out, "gumbel8_cartpole_seed1", [50, 100, 250, 490])
            train_run(out, "gumbel8_cartpole_seed2", [20, 30, 40, 60])
            train_run(out, "puct8_pendulum_seed0", [-900, -300, -190], wall_per_line=5.0)
            s = se.variants(out)
            v = s["cartpole"]["gumbel8"]
            # 200: seeds 0 and 1 at 2k and 3k steps (seed 2 never): the median of the two.
            self.assertEqual(v["median_reach"]["200"], {"env_steps": 2500, "wall_s": 25.0})
            self.assertEqual(v["reached"], {"200": 2, "475": 2})
            self.assertEqual(v["median_best_eval"], 480)
            self.assertEqual(v["median_curve"][2], [3000, 250])
            self.assertEqual(v["knobs"]["root"], "gumbel")
            p = s["pendulum"]["puct8"]
            self.assertEqual(p["median_reach"]["-200"]["env_steps"], 3000)
            # One seed of three reaching a bar is not a median.
            train_run(out, "rr1_cartpole_seed0", [500, 9, 9])
            train_run(out, "rr1_cartpole_seed1", [9, 9, 9])
            train_run(out, "rr1_cartpole_seed2", [9, 9, 9])
            r = se.variants(out)["cartpole"]["rr1"]
            self.assertIsNone(r["median_reach"]["475"]["env_steps"])
            self.assertIn("| rr1 |", se.readme({"variants": se.variants(out), "search": {}, "deadline": []}, out))

    def test_wallclock_speedup_and_phases(self):
        with tempfile.TemporaryDirectory() as tmp:
            out = pathlib.Path(tmp)
            for seed, wall in ((0, 10.0), (1, 12.0), (2, 30.0)):
                train_run(out, f"wc_base_cartpole_seed{seed}", [100, 300], wall_per_line=wall)
            for seed, wall in ((0, 5.0), (1, 8.0), (2, 6.0)):
                train_run(out, f"wc_head_cartpole_seed{seed}", [100, 320], wall_per_line=wall)
                run = out / f"wc_head_cartpole_seed{seed}"
                lines = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
                for l in lines:
                    l["timing"] = {"collect_s": 1.0, "learn_s": wall, "reanalyse_s": 0.0, "iteration_s": wall,
                                   "eval_s": 0.5, "max_snapshot_lag_updates": 64 + seed}
                (run / "metrics.jsonl").write_text("".join(json.dumps(l) + "\n" for l in lines))
            rows = se.wallclock_study(out, se.variants(out))
            self.assertEqual(len(rows), 1)
            r = rows[0]
            # Medians of the last lines' wall_s: base 24 (of 20, 24, 60), head 12 (of 10, 16, 12).
            self.assertEqual((r["base_wall_s"], r["head_wall_s"], r["speedup"]), (24.0, 12.0, 2.0))
            self.assertEqual(r["head_final_eval"], 320)
            self.assertEqual(r["head_phases_s"]["learn_s"], 12.0, "the median seed's sum over two lines")
            self.assertEqual(r["head_phases_s"]["max_snapshot_lag_updates"], 65)
            text = "\n".join(se.wallclock_table(rows))
            self.assertIn("| cartpole | 24 | 12 | 2.00× |", text)


class ProtocolsSummaryTest(unittest.TestCase):
    def test_verdicts_seen_of_smuzero_and_the_separating_eps(self):
        with tempfile.TemporaryDirectory() as tmp:
            out = pathlib.Path(tmp)
            (out / "cartpole_reference_returns.json").write_text(json.dumps({"constant_action": {"mean": 10.0}}))
            for seed in (0, 1):
                protocol_report(out, "smuzero", seed, 310.0, {0.2: (None, {"ppo-default-s0": 12.0, "mad": 40.0}, 300.0),
                                                               0.1: (None, {"ppo-default-s0": 60.0, "corner:++--": 50.0}, 305.0)})
                protocol_report(out, "robustzero", seed, 400.0, {0.2: (30.0, {"ppo-default-s0": 20.0}, 350.0),
                                                                  0.1: (90.0, {"ppo-default-s0": 45.0}, 290.0)})
            s = sp.collect(out)["cartpole"]
            at = s["at"]["0.2"]
            self.assertEqual(at["smuzero"]["seen"]["median"], 12.0, "S-MuZero's seen is its ppo-default")
            self.assertNotIn("seen", s["at"]["0.1"]["smuzero"], "only at the training attacker's eps")
            self.assertEqual(s["at"]["0.1"]["smuzero"]["adaptive"]["median"], 50.0)
            v = sp.verdict(at, "seen")
            self.assertTrue(v["yes"] and not v["complete"])
            self.assertFalse(sp.verdict(s["at"]["0.1"], "adaptive")["yes"], "45 < 50")
            self.assertFalse(sp.verdict(s["at"]["0.1"], "random")["yes"], "290 < 305")
            # 0.1: 50 >= 10 + 0.1 (310 - 10) = 40, so it separates; 0.2 (12) does not.
            self.assertEqual(sp.separating("cartpole", s, out)["eps"], 0.1)

    def test_legacy_rows_of_a_format_2_report(self):
        r = {"format": 2, "natural": {"attack": "none", "mean": 9.0},
             "at": [{"eps": 0.2, "adaptive": [{"attack": "ppo-entropy-s0", "mean": 1.0},
                                              {"attack": "ppo-default-s0", "mean": 2.0},
                                              {"attack": "ddpg-s0", "mean": 3.0}, {"attack": "mad", "mean": 4.0}],
                     "random": [{"attack": "uniform", "mean": 5.0}, {"attack": "gaussian", "mean": 6.0}]}]}
        rows = {x["scenario"]: x["mean"] for x in reports.legacy_rows(r)}
        self.assertEqual(rows, {"natural": 9.0, "worst-case": 2.0, "random": 5.0, "unseen: gaussian": 6.0,
                                "unseen: ddpg": 3.0, "unseen: mad": 4.0})
        self.assertEqual(reports.headline_eps(r), 0.2)
