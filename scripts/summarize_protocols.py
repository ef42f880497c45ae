#!/usr/bin/env python3
"""Summarises a [judges.protocols] family: summary.json and README.md, from its report.json files.

    python3 scripts/summarize_protocols.py results/<family>

Each run folder <agent>_<env>_seed<k>/ holds `rz_train robustness`'s report (format 2): at every
budget, the seen attacker (the fixed one the agent was trained against: the paper's protocol),
the transfer attacker (another seed's), the adaptive portfolio's minimum and the worse of the
two noises. Per env, budget and agent this writes the median over seeds of each protocol, and
per protocol a verdict: is RobustZero above every S-MuZero variant (by median; "by seed" when its
worst seed is above their best)?

S-MuZero's judge is given no --seen: the fixed attacker *is* its PPO adversary ppo-default-s<k>
at the family's eps (the adaptive portfolio trains exactly it), so that row is its seen figure.
The single-PPO column is ppo-default-s<k> for every agent: the former protocol's worst case.

The separating eps of an env: the largest budget at which S-MuZero's median adaptive worst case
keeps at least a tenth of the way from the task's floor (CartPole: the constant-action return,
cartpole_reference_returns.json beside the reports) to its natural return. Standard library only.
"""

import json
import pathlib
import re
import statistics
import sys

AGENTS = ["robustzero", "smuzero", "smuzero-worst", "smuzero-random", "robustzero-w1", "robustzero-w1win"]
BASELINES = ["smuzero", "smuzero-worst", "smuzero-random"]
# robustzero-w1 (w1 held at 1, the paper's ablation) and robustzero-w1win (robust.w1_ctr_window
# = 100, an option, not the paper) are tabled beside the others for issue 28's w1 study; the
# verdicts are the paper's RobustZero's alone.
LABEL = {"robustzero": "RobustZero", "smuzero": "S-MuZero", "smuzero-worst": "S-MuZero-worst",
         "smuzero-random": "S-MuZero-random", "robustzero-w1": "RobustZero/w1",
         "robustzero-w1win": "RobustZero-w1win"}
SATURATED = 0.99  # w1 within 1 % of 1: the w1 ablation (w1 = 1) in effect
PROTOCOLS = ["seen", "transfer", "adaptive", "single_ppo", "random"]
RUN = re.compile(r"^(?P<agent>[a-z0-9-]+)_(?P<env>[a-z0-9]+)_seed(?P<seed>\d+)$")


IMPROVING_MARGIN = 0.02  # rz_train robustness's report::IMPROVING_MARGIN


def still_improving(tenths: list) -> bool:
    """rz_train's curve verdict, recomputed from a row's tenths: the last tenth below every earlier
    one by more than IMPROVING_MARGIN of the curve's range (reports written before the margin
    existed flag any last-tenth gain, a curve jittering at the floor included)."""
    if len(tenths) < 2:
        return True
    margin = IMPROVING_MARGIN * (max(tenths) - min(tenths))
    return all(tenths[-1] < e - margin for e in tenths[:-1])


def worst_improving(at: dict) -> bool:
    w = at["adaptive_worst"]
    row = next((r for r in at["adaptive"] if r["attack"] == w["attack"]), {})
    curve = (row.get("adversary") or {}).get("curve")
    return bool(curve) and still_improving(curve["tenths"])


def cells_of(report: dict, agent: str) -> dict:
    """{eps: {protocol: mean}} of one report."""
    out = {}
    for at in report["at"]:
        c = {}
        if at["seen"]:
            c["seen"] = at["seen"][0]["mean"]
        if at["transfer"]:
            c["transfer"] = min(r["mean"] for r in at["transfer"])
        if at["adaptive_worst"]:
            c["adaptive"] = at["adaptive_worst"]["mean"]
            c["adaptive_by"] = at["adaptive_worst"]["attack"]
            c["adaptive_still_improving"] = worst_improving(at)
        single = [r for r in at["adaptive"] if re.fullmatch(r"ppo-default-s\d+", r["attack"])]
        if single:
            c["single_ppo"] = single[0]["mean"]
        if at["random_worst"]:
            c["random"] = at["random_worst"]["mean"]
        out[at["eps"]] = c
    if agent == "smuzero" and report["at"] and "single_ppo" in out[report["at"][0]["eps"]]:
        first = out[report["at"][0]["eps"]]
        first["seen"] = first["single_ppo"]
    return out


def training_of(rep: pathlib.Path) -> dict | None:
    """Mean decay per update and the final ‖θ‖ from the train_metrics.jsonl beside a report."""
    path = rep / "train_metrics.jsonl"
    if not path.is_file():
        return None
    lines = [json.loads(l) for l in path.read_text().splitlines() if l.strip()]
    part = [l.get("robust") or l.get("loss") or {} for l in lines]
    decay = [p["decay_per_step"] for p in part if "decay_per_step" in p]
    norm = [p.get("param_norm_theta", p.get("param_norm")) for p in part]
    norm = [n for n in norm if n is not None]
    if not decay:
        return None
    return {"mean_decay_per_update": statistics.fmean(decay), "final_param_norm": norm[-1] if norm else None}


def stats(values: list) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "n": len(values)}


def collect(folder: pathlib.Path) -> dict:
    """{env: {eps: {agent: {protocol: {median, min, max, n, seeds}}, natural ...}}}."""
    raw: dict = {}
    for rep in sorted(folder.glob("*/report.json")):
        m = RUN.match(rep.parent.name)
        if not m or m["agent"] not in AGENTS:
            continue
        r = json.loads(rep.read_text())
        if r.get("format") != 2:
            continue
        env, agent, seed = m["env"], m["agent"], int(m["seed"])
        per = raw.setdefault(env, {}).setdefault(agent, {})
        per[seed] = {"natural": r["natural"]["mean"], "unit": r["eps_unit"], "cells": cells_of(r, agent),
                     "env_steps": r["agent_env_steps"], "training": training_of(rep.parent)}
    out = {}
    for env, agents in raw.items():
        budgets = sorted({e for a in agents.values() for s in a.values() for e in s["cells"]}, reverse=True)
        out[env] = {"unit": next(iter(next(iter(agents.values())).values()))["unit"], "budgets": budgets,
                    "natural": {}, "at": {}}
        out[env]["training"] = {}
        for agent, seeds in agents.items():
            out[env]["natural"][agent] = {**stats([s["natural"] for s in seeds.values()]), "seeds": sorted(seeds)}
            decay = [s["training"]["mean_decay_per_update"] for s in seeds.values() if s["training"]]
            norms = [s["training"]["final_param_norm"] for s in seeds.values()
                     if s["training"] and s["training"]["final_param_norm"] is not None]
            if decay:
                out[env]["training"][agent] = {"mean_decay_per_update": statistics.median(decay),
                                               "final_param_norm": statistics.median(norms) if norms else None}
        for e in budgets:
            at = out[env]["at"].setdefault(str(e), {})
            for agent, seeds in agents.items():
                cell = {}
                for p in PROTOCOLS:
                    vals = {k: s["cells"][e][p] for k, s in seeds.items() if p in s["cells"].get(e, {})}
                    if vals:
                        cell[p] = {**stats(list(vals.values())), "seeds": sorted(vals)}
                improving = [k for k, s in seeds.items() if s["cells"].get(e, {}).get("adaptive_still_improving")]
                cell["adaptive_still_improving_seeds"] = sorted(improving)
                cell["adaptive_by"] = {k: s["cells"][e].get("adaptive_by") for k, s in sorted(seeds.items())
                                       if e in s["cells"]}
                at[agent] = cell
    return out


def verdict(at: dict, protocol: str) -> dict | None:
    rz = at.get("robustzero", {}).get(protocol)
    others = {b: at[b][protocol] for b in BASELINES if protocol in at.get(b, {})}
    if rz is None or not others:
        return None
    best = max(others, key=lambda b: others[b]["median"])
    return {"yes": all(rz["median"] > o["median"] for o in others.values()),
            "by_seed": all(rz["min"] > o["max"] for o in others.values()),
            "best": best, "best_median": others[best]["median"], "median": rz["median"],
            "complete": len(others) == len(BASELINES)}


def separating(env: str, summary: dict, folder: pathlib.Path) -> dict | None:
    ref = folder / f"{env}_reference_returns.json"
    if env != "cartpole" or not ref.is_file():
        return None
    floor = json.loads(ref.read_text())["constant_action"]["mean"]
    nat = summary["natural"].get("smuzero")
    if nat is None:
        return None
    ok = [float(e) for e, at in summary["at"].items()
          if "adaptive" in at.get("smuzero", {})
          and at["smuzero"]["adaptive"]["median"] >= floor + 0.1 * (nat["median"] - floor)]
    return {"floor": floor, "rule": "largest eps where S-MuZero's median adaptive worst case >= floor + "
                                    "0.1 x (its natural median - floor)", "eps": max(ok) if ok else None}


def fmt(c: dict | None) -> str:
    if not c:
        return "–"
    return f"{c['median']:.1f}" + (f" [{c['min']:.0f}, {c['max']:.0f}]" if c["n"] > 1 else "")


def say(v: dict | None) -> str:
    if v is None:
        return "n/a"
    word = ("yes (by seed)" if v["by_seed"] else "yes") if v["yes"] else "no"
    return f"{word}: {v['median']:.1f} vs {v['best_median']:.1f} ({LABEL[v['best']]})" + \
        ("" if v["complete"] else ", not every baseline judged")


def readme(folder: pathlib.Path, summary: dict) -> str:
    lines = [f"# {folder.name}: three protocols side by side",
             "",
             "Generated by `python3 scripts/summarize_protocols.py "
             f"{folder.as_posix()}` from the report.json files (the driver runs it).",
             "Cells: median over seeds of each agent's mean return over the report's episodes, "
             "[min, max] over seeds. seen: the fixed training attacker (the paper's protocol); "
             "transfer: another seed's; adaptive: the minimum over the portfolio trained and searched "
             "against that agent at that eps; single PPO: the former protocol's one PPO adversary; "
             "random: the worse of uniform and Gaussian noise.",
             "The seen and transfer attackers, named in the reports by their runs/ folders "
             "(attacker_<env>_seed<k>_eps<e>), are the training attackers: S-MuZero seed k's PPO judge "
             "ppo-default-s<k> at the family's eps, whose weights are committed in "
             "smuzero_<env>_seed<k>/eps<e>/adversaries/ (the driver checks they match). Each agent's weights "
             "are in its folder's agent/ (not the w1 study's RobustZero/w1 and -w1win: their manifest groups train "
             "them again), so `rz_train robustness --checkpoint <folder>/agent` re-judges it; "
             "the other adversaries' weights are not committed (a rerun trains them again).", ""]
    for env, s in sorted(summary.items()):
        sep = s.get("separating")
        lines += [f"## {env} (eps in {s['unit']} units)", ""]
        nat = " · ".join(f"{LABEL[a]} {fmt(s['natural'][a])}" for a in AGENTS if a in s["natural"])
        lines += [f"Natural: {nat}.", ""]
        tr = s.get("training", {})
        if tr:
            lines += ["Training (median over seeds): mean decay of θ per update, final ‖θ‖ — " +
                      " · ".join(f"{LABEL[a]} {tr[a]['mean_decay_per_update']:.2e}, "
                                 f"{tr[a]['final_param_norm']:.1f}" for a in AGENTS
                                 if a in tr and tr[a]["final_param_norm"] is not None) + ".", ""]
            if s.get("decay_ratio"):
                lines += [f"Largest / smallest mean decay across agents: {s['decay_ratio']:.2f}×.", ""]
        if sep:
            which = sep["eps"] if sep["eps"] is not None else "none of the budgets"
            lines += [f"Separating eps: {which} ({sep['rule']}; floor {sep['floor']:.1f}).", ""]
        for e in s["budgets"]:
            at = s["at"][str(e)]
            lines += [f"### eps {e}", "", "| agent | seeds | seen | transfer | adaptive | single PPO | random |",
                      "|---|---|---|---|---|---|---|"]
            for a in AGENTS:
                if a not in at or not any(p in at[a] for p in PROTOCOLS):
                    continue
                c = at[a]
                n = len(s["natural"][a]["seeds"])
                lines.append(f"| {LABEL[a]} | {n} | " + " | ".join(fmt(c.get(p)) for p in PROTOCOLS) + " |")
            lines.append("")
            for p in ("seen", "adaptive", "random"):
                lines.append(f"- RobustZero above every S-MuZero variant, {p}: {say(s['verdicts'][str(e)].get(p))}")
            improving = {a: at[a]["adaptive_still_improving_seeds"] for a in AGENTS
                         if a in at and at[a]["adaptive_still_improving_seeds"]}
            if improving:
                lines.append("- Adaptive worst case set by a learned attacker still improving at its last "
                             "tenth: " + ", ".join(f"{LABEL[a]} seeds {v}" for a, v in improving.items()))
            below = all(c["adaptive"]["max"] <= c["single_ppo"]["max"] and c["adaptive"]["min"] <= c["single_ppo"]["min"]
                        for c in (at[a] for a in AGENTS if a in at) if "adaptive" in c and "single_ppo" in c)
            lines.append(f"- Adaptive worst case at or below the single-PPO figure: {'yes' if below else 'NO'}")
            by = {a: sorted(set(v for v in at[a]["adaptive_by"].values() if v)) for a in AGENTS if a in at}
            by = {a: v for a, v in by.items() if v}
            lines.append("- Adaptive worst case found by: " + "; ".join(f"{LABEL[a]} {', '.join(v)}"
                                                                         for a, v in by.items()))
            lines.append("")
    return "\n".join(lines) + "\n"


def w1_trajectory(rep: pathlib.Path) -> dict | None:
    """w1 over one RobustZero run's train_metrics.jsonl: each line's mean, min and max over its
    updates; `saturated_from`: the first env step from which every later line's mean w1 is at
    least SATURATED (None when it never stays there)."""
    path = rep / "train_metrics.jsonl"
    if not path.is_file():
        return None
    lines = [json.loads(l) for l in path.read_text().splitlines() if l.strip()]
    rows = [(l["env_steps"], l["robust"]) for l in lines if "w1_min" in (l.get("robust") or {})]
    if not rows:
        return None
    saturated_from = None
    for step, r in reversed(rows):
        if r["w1"] < SATURATED:
            break
        saturated_from = step
    later = [r["w1"] for _, r in rows[1:]] or [rows[0][1]["w1"]]
    return {"mean_after_first_line": statistics.fmean(later), "min": min(r["w1_min"] for _, r in rows),
            "max": max(r["w1_max"] for _, r in rows), "saturated_from": saturated_from,
            "final_ctr_wc": rows[-1][1].get("ctr_wc")}


def w1_section(folder: pathlib.Path) -> list[str]:
    """Issue 28's w1 study: where the paper's w1 saturates, and the window option beside it."""
    runs = []
    for rep in sorted(folder.glob("robustzero*_seed*/")):
        m = RUN.match(rep.name)
        t = w1_trajectory(rep) if m else None
        if t:
            runs.append((rep.name, t))
    if not runs:
        return []
    lines = ["## w1 over training (issue 28)", "",
             "Eq. 7's w1 = 2·σ(−λ1(L̃_ctr + 1)), smoothed (Eq. 12). Per run: the mean of the logged w1 after the "
             "first line (each line averages its updates), the smallest and largest w1 of any update, and the "
             f"env step from which every later line's mean w1 is at least {SATURATED} (within 1 % of 1: the w1 "
             "ablation in effect). RobustZero-w1win reads L̃_ctr min-max normalised over the last 100 updates "
             "(`robust.w1_ctr_window`, configs/w1_window100.json).", "",
             "| run | mean w1 | min w1 | max w1 | saturated from env step | final L̃_ctr (WC) |", "|---|---|---|---|---|---|"]
    for name, t in runs:
        sat = "never" if t["saturated_from"] is None else f"{t['saturated_from']}"
        ctr = "–" if t["final_ctr_wc"] is None else f"{t['final_ctr_wc']:.3f}"
        lines.append(f"| {name} | {t['mean_after_first_line']:.3f} | {t['min']:.3f} | {t['max']:.4f} | {sat} | {ctr} |")
    return lines + [""]


def w2_runaway(folder: pathlib.Path) -> list[str]:
    """The table of w2_unbounded/*_metrics.jsonl: RobustZero trained before robust.w2_max, kept
    to show why the bound exists."""
    files = sorted((folder / "w2_unbounded").glob("*_metrics.jsonl"))
    if not files:
        return []
    lines = ["## Why robust.w2_max: the unbounded w2 runs away", "",
             "RobustZero trained with the paper's unbounded w2 = λ2·‖∇θ L'‖/‖θ‖ as a decoupled decay (same seeds, "
             "budget and attacker as above; their metrics in `w2_unbounded/`). w2 grows as ‖θ‖ shrinks, which "
             "shrinks ‖θ‖ further:", "",
             "| run | env steps | greedy eval return | w2 | decay of θ per update | ‖θ‖ |", "|---|---|---|---|---|---|"]
    for f in files:
        for l in f.read_text().splitlines():
            d = json.loads(l)
            r = d.get("robust", {})
            lines.append(f"| {f.name.removesuffix('_metrics.jsonl')} | {d['env_steps']} | {d.get('eval_return', 0):.1f} | "
                         f"{r.get('w2', 0):.3f} | {r.get('decay_per_step', 0):.2e} | {r.get('param_norm_theta', 0):.1f} |")
    return lines + [""]


def main() -> int:
    folder = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/robust_protocols")
    summary = collect(folder)
    for env, s in summary.items():
        s["verdicts"] = {str(e): {p: verdict(s["at"][str(e)], p) for p in ("seen", "transfer", "adaptive", "random")}
                         for e in s["budgets"]}
        s["separating"] = separating(env, s, folder)
        d = [t["mean_decay_per_update"] for t in s["training"].values()]
        s["decay_ratio"] = max(d) / min(d) if d and min(d) > 0 else None
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (folder / "README.md").write_text(readme(folder, summary) + "\n".join(w1_section(folder) + w2_runaway(folder)))
    print(f"wrote {folder / 'summary.json'} and README.md ({sum(len(s['natural']) for s in summary.values())} "
          "agent groups)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
