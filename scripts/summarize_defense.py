#!/usr/bin/env python3
"""Summarises results/defenses: summary.json and README.md, from its report.json files.

    python3 scripts/summarize_defense.py results/defenses [results/robust_protocols]

Each folder <agent>_cartpole_seed<k>_<defense>/ (defense: filter, ball, ball_agg-mean, filter_ball)
holds `rz_train robustness --filter/--defense`'s report
(format 2) for the committed agent results/robust_protocols/<agent>_cartpole_seed<k>/agent at one
budget (an agent trained with a defense, such as smuzero-sa1000, is trained by the script and
also judged bare: its <defense> is `bare` and its undefended figures come from that report): the bare agent's natural return, the defended agent's natural return at that budget's
radius, and the seen, adaptive (every member trained or searched against the defended agent) and
random protocols. Beside each defended figure sits the same agent's undefended one at the same
budget, from results/robust_protocols/<agent>_cartpole_seed<k>/report.json (same evaluation
episodes and seed; its portfolio trained against the bare agent).

The issue's bar (issue 29): the defended agent's adaptive worst case at least twice as far above
the task's floor (the constant-action return, results/robust_protocols/cartpole_reference_returns
.json) as undefended S-MuZero-random's, with a natural return within 5 % of S-MuZero's
(medians over seeds). Standard library only.
"""

import json
import pathlib
import re
import statistics
import sys
import textwrap

RUN = re.compile(r"^(?P<agent>[a-z0-9-]+)_(?P<env>cartpole)_seed(?P<seed>\d+)_(?P<defense>(ball|filter|bare).*)$")
LABEL = {"robustzero": "RobustZero", "smuzero": "S-MuZero", "smuzero-random": "S-MuZero-random",
         "smuzero-sa1000": "S-MuZero + SA κ 1000"}
SOURCE = pathlib.Path("results/robust_protocols")


def at_eps(report: dict, eps: float) -> dict | None:
    return next((a for a in report["at"] if abs(a["eps"] - eps) < 1e-12), None)


def protocols(at: dict) -> dict:
    """{protocol: mean} at one budget, and the worst adaptive member."""
    c = {"adaptive": at["adaptive_worst"]["mean"], "adaptive_by": at["adaptive_worst"]["attack"],
         "random": at["random_worst"]["mean"]}
    if at["seen"]:
        c["seen"] = at["seen"][0]["mean"]
    return c


def entry(folder: pathlib.Path, m: re.Match, source: pathlib.Path) -> dict:
    report = json.loads((folder / "report.json").read_text())
    at = report["at"][0]
    eps = at["eps"]
    base_path = source / f"{m['agent']}_{m['env']}_seed{m['seed']}" / "report.json"
    if not base_path.is_file():
        # An agent trained here (not in results/robust_protocols): its own bare report.
        base_path = folder.parent / f"{m['agent']}_{m['env']}_seed{m['seed']}_bare" / "report.json"
    base = json.loads(base_path.read_text()) if base_path.is_file() else None
    base_at = at_eps(base, eps) if base else None
    worst = next((r for r in at["adaptive"] if r["attack"] == at["adaptive_worst"]["attack"]), {})
    long = {}
    for side, tag in (("defended", m["defense"]), ("undefended", "bare")):
        p = folder.parent / "long_ppo" / f"{m['agent']}_{m['env']}_seed{m['seed']}_{tag}.json"
        if m["defense"] != "bare" and p.is_file():
            long[side] = json.loads(p.read_text())["mean"]
    return {
        "agent": m["agent"], "seed": int(m["seed"]), "defense": report["defense"], "eps": eps,
        "natural_bare": report["natural"]["mean"], "natural_defended": at["natural"]["mean"],
        "overridden_natural": at["natural"].get("overridden"),
        "overridden_worst": worst.get("overridden"),
        "defended": protocols(at), "undefended": protocols(base_at) if base_at else None,
        "long_ppo": long or None,
        "adaptive_all": min([protocols(at)["adaptive"]] + ([long["defended"]] if "defended" in long else [])),
    }


def bar_of(rand: dict, smz: dict, floor: float, eps: float, seeds: list) -> dict | None:
    """Issue 29's bar from undefended S-MuZero-random's adaptive worst case and S-MuZero's natural
    return ({seed: figure}) on `seeds` (those of them each has), or None when either has none."""
    r = [rand[k] for k in seeds if k in rand]
    n = [smz[k] for k in seeds if k in smz]
    if not r or not n:
        return None
    rand_adv, smz_nat = median(r), median(n)
    return {"eps": eps, "floor": floor, "seeds": sorted(seeds), "smuzero_random_seeds": [k for k in sorted(seeds) if k in rand],
            "smuzero_random_adaptive": rand_adv, "smuzero_natural": smz_nat,
            "adaptive_needed": round(floor + 2 * (rand_adv - floor), 2), "natural_needed": round(0.95 * smz_nat, 2)}


def median(xs: list) -> float | None:
    xs = [x for x in xs if x is not None]
    return round(statistics.median(xs), 2) if xs else None


def summarise(folder: pathlib.Path, source: pathlib.Path = SOURCE) -> dict:
    rows = []
    for d in sorted(p for p in folder.iterdir() if (p / "report.json").is_file()):
        m = RUN.match(d.name)
        if m:
            rows.append(entry(d, m, source))
    floor = json.loads((source / "cartpole_reference_returns.json").read_text())["constant_action"]["mean"]
    groups = {}
    for r in rows:
        groups.setdefault((r["agent"], r["defense"]), []).append(r)
    table = []
    for (agent, defense), rs in sorted(groups.items()):
        table.append({
            "agent": agent, "defense": defense, "seeds": [r["seed"] for r in rs],
            "natural_bare": median([r["natural_bare"] for r in rs]),
            "natural_defended": median([r["natural_defended"] for r in rs]),
            **{f"{p}_{side}": median([(r[side] or {}).get(p) for r in rs])
               for p in ("adaptive", "seen", "random") for side in ("defended", "undefended")},
            "overridden_natural": median([r["overridden_natural"] for r in rs]),
            "adaptive_defended_all": median([r["adaptive_all"] for r in rs]),
            **{f"long_ppo_{side}": median([(r["long_ppo"] or {}).get(side) for r in rs])
               for side in ("defended", "undefended")},
        })
    bar = None
    eps = sorted({r["eps"] for r in rows})
    if len(eps) == 1:
        rand, smz = {}, {}
        for p in sorted(source.glob("*_cartpole_seed*/report.json")):
            m = re.match(r"^(?P<agent>[a-z0-9-]+)_cartpole_seed(?P<seed>\d+)$", p.parent.name)
            rep = json.loads(p.read_text())
            at = at_eps(rep, eps[0])
            if m and m["agent"] == "smuzero-random" and at:
                rand[int(m["seed"])] = at["adaptive_worst"]["mean"]
            if m and m["agent"] == "smuzero":
                smz[int(m["seed"])] = rep["natural"]["mean"]
        if rand and smz:
            bar = bar_of(rand, smz, floor, eps[0], sorted(set(rand) | set(smz)))
            for t in table:
                # Like with like: the undefended references on this row's seeds only.
                own = bar_of(rand, smz, floor, eps[0], t["seeds"])
                t["bar_on_its_seeds"] = own
                t["meets_bar"] = (own is not None and t["adaptive_defended_all"] is not None
                                  and t["adaptive_defended_all"] >= own["adaptive_needed"]
                                  and t["natural_defended"] >= own["natural_needed"])
    switch = {}
    for p in sorted((folder / "switch").glob("*.json")) if (folder / "switch").is_dir() else []:
        m = re.match(r"^(?P<run>[a-z0-9-]+_cartpole_seed\d+)_switch(?P<attack>.+)_(?P<side>bare|filter)$", p.stem)
        if m:
            r = json.loads(p.read_text())
            cell = switch.setdefault(m["run"], {}).setdefault(m["side"], {"worst": None, "by": None, "n": 0})
            cell["n"] += 1
            if cell["worst"] is None or r["mean"] < cell["worst"]:
                cell["worst"], cell["by"] = r["mean"], r["attack"]
    return {"switch": switch, "what": "median over seeds per agent and defense at eps 0.05 raw: natural (bare, defended) and the "
                    "adaptive, seen and random protocols, defended and undefended",
            "floor": floor, "bar": bar, "table": table, "runs": rows}


def fmt(x) -> str:
    return "–" if x is None else f"{x:.1f}"


def readme(s: dict) -> str:
    lines = [
        "# defenses: run-time defenses on CartPole (issue 29)",
        "",
        textwrap.fill("Made by `bash scripts/reproduce_defense.sh` (manifest.toml); summarised by "
        "`python3 scripts/summarize_defense.py results/defenses`. The agents are the committed "
        "50k-step CartPole agents of `results/robust_protocols/`, unchanged (no retraining); the "
        "defenses are the bias-estimating filter (`--filter bias`, `rz_core::filter`) and the "
        "ε-ball max–min (`--defense ball`, `rz_core::defense`). Every adaptive attacker here was "
        "trained or searched against the **defended** agent (`rz_train robustness --filter/--defense`; "
        "with the filter the portfolio also holds the white-box stealth search on its dynamics), "
        "ε = 0.05 raw (the separating budget). Medians over seeds; \"undefended\" is the same "
        "agent's figure in `results/robust_protocols` at the same ε, its portfolio trained against "
        "the bare agent.", 100, break_on_hyphens=False),
        "",
        "| agent | defense | seeds | natural bare | natural defended | adaptive defended | adaptive "
        "undefended | seen def. / undef. | random def. / undef. | overrides (clean) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in s["table"]:
        lines.append(
            f"| {LABEL.get(t['agent'], t['agent'])} | `{t['defense']}` | {t['seeds']} | {fmt(t['natural_bare'])} | "
            f"{fmt(t['natural_defended'])} | {fmt(t['adaptive_defended'])} | {fmt(t['adaptive_undefended'])} | "
            f"{fmt(t['seen_defended'])} / {fmt(t['seen_undefended'])} | "
            f"{fmt(t['random_defended'])} / {fmt(t['random_undefended'])} | "
            f"{fmt(100 * t['overridden_natural']) + ' %' if t['overridden_natural'] is not None else '–'} |")
    longs = [t for t in s["table"] if t.get("long_ppo_defended") is not None]
    if longs:
        lines += ["", "Longer attackers (PPO, 200k steps instead of 50k, seed 100; `long_ppo/`), medians over seeds:", "",
                  "| agent | defense | long PPO defended | long PPO undefended |", "|---|---|---|---|"]
        for t in longs:
            lines.append(f"| {LABEL.get(t['agent'], t['agent'])} | `{t['defense']}` | {fmt(t['long_ppo_defended'])} | "
                         f"{fmt(t['long_ppo_undefended'])} |")
    if s.get("switch"):
        lines += ["", "A temporal attack family outside the portfolio: a corner whose sign flips every P steps "
                      "(`switch:SIGNS@P`, 4 corners × P in 5, 20, 50, 100; `switch/`), the worst of each:", "",
                  "| run | bare | filtered (`bias`) |", "|---|---|---|"]
        for run, c in sorted(s["switch"].items()):
            cells = [f"{c[k]['worst']:.1f} ({c[k]['by']}, of {c[k]['n']})" if k in c else "–" for k in ("bare", "filter")]
            lines.append(f"| {run} | {cells[0]} | {cells[1]} |")
    b = s["bar"]
    if b:
        lines += ["", textwrap.fill(
            "Issue 29's bar (on the adaptive worst case including the longer attackers): adaptive worst case at least "
            "twice as far above the floor as undefended S-MuZero-random's, natural at least 95 % of S-MuZero's, both "
            "taken on the defended row's own seeds (medians). Over every seed of `results/robust_protocols` it reads "
            f"adaptive ≥ {b['adaptive_needed']:.1f} (floor {b['floor']:.1f} + 2 × ({b['smuzero_random_adaptive']:.1f} "
            f"− floor), seeds {b['smuzero_random_seeds']}) and natural ≥ {b['natural_needed']:.1f} "
            f"(95 % of {b['smuzero_natural']:.1f}).", 100, break_on_hyphens=False), "",
            "| agent | defense | seeds | adaptive defended, all attacks | needed on those seeds | natural defended "
            "| needed | met |", "|---|---|---|---|---|---|---|---|"]
        for t in s["table"]:
            own = t.get("bar_on_its_seeds")
            if own is None:
                continue
            lines.append(f"| {LABEL.get(t['agent'], t['agent'])} | `{t['defense']}` | {t['seeds']} | "
                         f"{fmt(t['adaptive_defended_all'])} | {fmt(own['adaptive_needed'])} | "
                         f"{fmt(t['natural_defended'])} | {fmt(own['natural_needed'])} | "
                         f"{'**yes**' if t['meets_bar'] else 'no'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    folder = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/defenses")
    s = summarise(folder, pathlib.Path(sys.argv[2]) if len(sys.argv) > 2 else SOURCE)
    (folder / "summary.json").write_text(json.dumps(s, indent=1) + "\n")
    text = readme(s)
    notes = folder / "NOTES.md"
    if notes.is_file():
        text += "\n" + notes.read_text()
    (folder / "README.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
