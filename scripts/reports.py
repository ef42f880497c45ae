"""Reading `rz_train robustness` reports of either format (standard library only).

Format 1 (until issue 28) had `rows` with a `scenario` each (natural, worst-case, random,
unseen: gaussian|ddpg|mad) and rescaled eps sweeps; format 2 groups rows by protocol at every
budget (`natural`, `at[i].{seen,transfer,adaptive,random}`). The former protocol's rows are all
in a format-2 report at its first budget: worst-case is the PPO adversary ppo-default-s<seed>
(the same adversary::train call with the same seed), ddpg the portfolio's DDPG, mad its mad.
"""

import re


def legacy_rows(report: dict) -> list[dict]:
    """The report's rows as format 1 names them, each with scenario, attack, eps, mean, std."""
    if report.get("format", 1) < 2:
        return list(report.get("rows", []))
    rows = [{**report["natural"], "scenario": "natural"}]
    if not report.get("at"):
        return rows
    at = report["at"][0]

    def first(group: str, pattern: str) -> dict | None:
        return next((r for r in at[group] if re.fullmatch(pattern, r["attack"])), None)

    for scenario, group, pattern in (("worst-case", "adaptive", r"ppo-default-s\d+"), ("random", "random", "uniform"),
                                     ("unseen: gaussian", "random", "gaussian"), ("unseen: ddpg", "adaptive", r"ddpg-s\d+"),
                                     ("unseen: mad", "adaptive", "mad")):
        row = first(group, pattern)
        if row is not None:
            rows.append({**row, "scenario": scenario})
    return rows


def headline_eps(report: dict) -> float:
    """The report's (first) budget."""
    if report.get("format", 1) < 2:
        return report["eps"]
    return report["at"][0]["eps"] if report.get("at") else 0.0
