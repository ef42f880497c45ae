#!/usr/bin/env python3
"""Summarises results/defenses_hopper/ (made by scripts/reproduce_defense_hopper.sh) as Markdown.

    python3 scripts/summarize_defense_hopper.py results/defenses_hopper > results/defenses_hopper/README.md

Each folder <agent>_hopper_seed<k>_<tag>/ (agent: smuzero, robustzero; tag: bare, filter) holds
one `rz_train robustness`
report (format 2) at one budget in std units. The table gives, per report, the natural return of
the agent as judged (defense on, no attack), the adaptive worst case (the minimum over the
portfolio trained or searched against that very pipeline) and the worse random noise, then each
member; medians over seeds per defense follow, and issue 29's Hopper bar: adaptive worst case
>= 1,772 with natural >= 3,000 (ATLA-PPO's published median agent, LSTM + SA regulariser, keeps
1,772 of 3,291 under its strongest attack; Zhang et al., ICLR 2021).
"""

from __future__ import annotations

import json
import pathlib
import re
import statistics
import sys

RUN = re.compile(r"^(?P<algo>smuzero|robustzero)_hopper_seed(?P<seed>\d+)_(?P<tag>[a-z_-]+)$")
BAR_ADAPTIVE = 1772.0
BAR_NATURAL = 3000.0
ATLA = "ATLA-PPO (LSTM + SA), median of 21 agents: natural 3,291, strongest attack 1,772"


def member(attack: str) -> str:
    """A portfolio member's row name: each report's best corner (and stealth start) has its own
    signs, so they share one row."""
    for kind in ("corner", "stealth"):
        if attack.startswith(kind + ":"):
            return f"{kind} (the report's best)"
    return attack


def load(folder: pathlib.Path) -> list[dict]:
    rows = []
    for p in sorted(folder.glob("*_hopper_seed*/report.json")):
        m = RUN.match(p.parent.name)
        if not m:
            continue
        r = json.loads(p.read_text())
        if len(r["at"]) != 1:
            raise SystemExit(f"{p}: expected one budget, found {len(r['at'])}")
        at = r["at"][0]
        rows.append(
            {
                "algo": m["algo"],
                "seen": at["seen"][0]["mean"] if at["seen"] else None,
                "seed": int(m["seed"]),
                "tag": m["tag"],
                "defense": r.get("defense") or "none",
                "eps": at["eps"],
                "unit": r["eps_unit"],
                "episodes": r["episodes"],
                "natural_bare": r["natural"]["mean"],
                "natural": (at.get("natural") or r["natural"])["mean"],
                "adaptive": at["adaptive_worst"],
                "random": at["random_worst"],
                "members": {member(a["attack"]): a["mean"] for a in at["adaptive"] + at["random"]},
                "best_corner": next((a["attack"] for a in at["adaptive"] if a["attack"].startswith("corner:")), None),
                "still_improving": at.get("still_improving", []),
            }
        )
    return rows


def order(r: dict) -> tuple:
    """S-MuZero's reports first, then by seed and defense."""
    return (r["algo"] != "smuzero", r["seed"], r["tag"])


def label(r: dict) -> str:
    name = "" if r["algo"] == "smuzero" else f"{r['algo']} "
    return f"{name}seed {r['seed']} {r['tag']}"


def fmt(x: float | None) -> str:
    return "–" if x is None else f"{x:,.1f}"


def medians(rows: list[dict]) -> list[dict]:
    out = []
    for algo, tag in sorted({(r["algo"], r["tag"]) for r in rows}, key=lambda k: (k[0] != "smuzero", k)):
        rs = [r for r in rows if (r["algo"], r["tag"]) == (algo, tag)]
        nat = statistics.median(r["natural"] for r in rs)
        portfolio = statistics.median(r["adaptive"]["mean"] for r in rs)
        adv = statistics.median(r.get("adaptive_with_extra", r["adaptive"]["mean"]) for r in rs)
        out.append(
            {
                "algo": algo,
                "tag": tag,
                "defense": rs[0]["defense"],
                "seeds": sorted(r["seed"] for r in rs),
                "natural": nat,
                "adaptive_portfolio": portfolio,
                "adaptive": adv,
                "random": statistics.median(r["random"]["mean"] for r in rs),
                "kept": adv / nat if nat else None,
                "meets_bar": adv >= BAR_ADAPTIVE and nat >= BAR_NATURAL,
            }
        )
    return out


def readme(rows: list[dict]) -> str:
    eps = sorted({(r["eps"], r["unit"]) for r in rows})
    lines = [
        "# defenses_hopper: run-time defenses on Hopper-v5 (issue 29)",
        "",
        "Made by `bash scripts/reproduce_defense_hopper.sh`; summarised by `python3 "
        "scripts/summarize_defense_hopper.py results/defenses_hopper`.",
        f"Budget: ε {', '.join(f'{e} {u}' for e, u in eps)} (std: per-dimension standard deviations of "
        "the agent's frozen observation normaliser, the SA-PPO/ATLA unit).",
        "Every adaptive member (2 PPO seeds × 2 settings at 50k steps, DDPG at 50k, `mad`, 16 random "
        "corners, and with the filter the stealth search) was trained or searched against the agent "
        "*with its defense on*. Greedy evaluation, 10 episodes per row, seed 12345.",
        "",
        "RobustZero (seed 0: `assets/hopper_robustzero`; seeds 1-2: their runs of `results/robots/`) was trained "
        "against the seed-1 S-MuZero's strongest PPO of this portfolio (`ppo-default-s1`): its seen row.",
        "",
        "| agent | seed | defense | natural (bare) | natural (as judged) | seen | adaptive worst | random worst |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=order):
        a, n = r["adaptive"], r["random"]
        lines.append(
            f"| {r['algo']} | {r['seed']} | `{r['defense']}` | {fmt(r['natural_bare'])} | {fmt(r['natural'])} | "
            f"{fmt(r['seen'])} | {fmt(a['mean'])} ({a['attack']}) | {fmt(n['mean'])} ({n['attack']}) |"
        )
    lines += ["", "Medians over seeds (adaptive worst, all attacks: the portfolio's and those of `extra/` below):", "",
              "| agent | defense | seeds | natural | adaptive worst, portfolio | adaptive worst, all attacks | kept "
              f"| random worst | issue 29's bar (adaptive ≥ {BAR_ADAPTIVE:,.0f}, natural ≥ {BAR_NATURAL:,.0f}) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for m in medians(rows):
        kept = "–" if m["kept"] is None else f"{100 * m['kept']:.0f} %"
        lines.append(
            f"| {m['algo']} | `{m['defense']}` | {m['seeds']} | {fmt(m['natural'])} | {fmt(m['adaptive_portfolio'])} | "
            f"{fmt(m['adaptive'])} | {kept} | {fmt(m['random'])} | {'met' if m['meets_bar'] else 'not met'} |"
        )
    lines += ["", f"Reference: {ATLA}.", "", "Every member, per report:", ""]
    names = sorted({k for r in rows for k in r["members"]})
    keys = sorted(rows, key=order)
    lines.append("| attack | " + " | ".join(label(r) for r in keys) + " |")
    lines.append("|---|" + "---|" * len(keys))
    for name in names:
        lines.append(f"| {name} | " + " | ".join(fmt(r["members"].get(name)) for r in keys) + " |")
    improving = [f"{label(r)}: {', '.join(r['still_improving'])}" for r in keys if r["still_improving"]]
    if improving:
        lines += ["", "Adversaries still improving at the end of their training: " + "; ".join(improving) + "."]
    extras = [r for r in keys if r["extra"]]
    if extras:
        lines += ["", "Attacks outside the reports' portfolios (`extra/`), on the same 10 evaluation episodes: the "
                  "white-box `critic` (`--attack critic`, added after these reports; `rz_train robustness --critic` "
                  "now puts it in the portfolio) and a PPO trained 4× longer (200k env steps, seed 100; "
                  "seed 1 only):", "",
                  "| seed | defense | critic | long PPO | long PPO's last training return | adaptive worst, all attacks |",
                  "|---|---|---|---|---|---|"]
        for r in extras:
            c, lp = r["extra"].get("critic"), r["extra"].get("long_ppo")
            cell = lambda x: "–" if x is None else f"{fmt(x['mean'])} ± {fmt(x['std'])}"
            lines.append(f"| {r['seed']} | `{r['defense']}` | {cell(c)} | {cell(lp)} | "
                         f"{fmt(lp and lp['last_training_return'])} | {fmt(r['adaptive_with_extra'])} |")
    return "\n".join(lines) + "\n"


def load_extra(folder: pathlib.Path) -> dict:
    """extra/<attack>_seed<k>_<tag>.json: `rz_train eval` of an attack outside the reports'
    portfolios (`critic`; `long_ppo`, a longer PPO attacker whose folder lies beside it)."""
    out: dict = {}
    for p in sorted((folder / "extra").glob("*.json")):
        m = re.match(r"^(?P<attack>critic|long_ppo)_seed(?P<seed>\d+)_(?P<tag>[a-z_-]+)$", p.stem)
        if not m:
            continue
        r = json.loads(p.read_text())
        metrics = p.with_suffix("") / "metrics.jsonl"
        curve = [json.loads(x) for x in metrics.read_text().splitlines() if x.strip()] if metrics.is_file() else []
        returns = [c["victim_return"] for c in curve if c.get("victim_return") is not None]
        out.setdefault((int(m["seed"]), m["tag"]), {})[m["attack"]] = {
            "mean": r["mean"], "std": r["std"], "defense": r.get("defense") or "none",
            "last_training_return": returns[-1] if returns else None}
    return out


def main() -> None:
    folder = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/defenses_hopper")
    rows = load(folder)
    if not rows:
        raise SystemExit(f"no reports under {folder}")
    what = ("per defense, median over seeds of the Hopper agent's natural return as judged, its adaptive worst "
            "case and the worse random noise (eps 0.075 std)")
    extra = load_extra(folder)
    for r in rows:
        # extra/ holds attacks on the S-MuZero agents only.
        r["extra"] = extra.get((r["seed"], r["tag"]), {}) if r["algo"] == "smuzero" else {}
        worst = min([r["adaptive"]["mean"]] + [x["mean"] for x in r["extra"].values()])
        r["adaptive_with_extra"] = worst
    summary = {"what": what, "table": medians(rows), "reports": rows}
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    text = readme(rows)
    notes = folder / "NOTES.md"
    if notes.is_file():
        text += "\n" + notes.read_text()
    (folder / "README.md").write_text(text)
    sys.stdout.write(text)


if __name__ == "__main__":
    main()
