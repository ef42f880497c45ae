"""The four IEEE feeders: where their OpenDSS files are, what each system's constants are, and
the two things read from the files before the engine compiles them (the loads' daily
loadshape names, and the batteries of Battery.csv).

Circuit data: PowerGym's packaging of the IEEE 13/34/123/8500 test feeders (MIT licence), in
shipped in `rz_voltvar/data/powergym-systems/` (read-only; never written; its SOURCE.md and LICENSE say
where it comes from).
`RZ_POWERGYM_SYSTEMS` overrides the location.
"""
from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass
from pathlib import Path

DATA_ENV_VAR = "RZ_POWERGYM_SYSTEMS"

# Step of the 33 tap / battery levels (index 0..32) and the level meaning "idle battery".
NUM_LEVELS = 33
MID_LEVEL = 16


@dataclass(frozen=True)
class RewardWeights:
    """r = -power_w * clip(loss ratio, 0, 1) + V - (cap_w*Σ|Δcap| + reg_w*Σ|Δtap| +
    dis_w*Σ max(0, kW_set)/max_kw + [t = 24]*soc_w*Σ|SOC - SOC0|)."""

    power_w: float
    dis_w: float
    soc_w: float = 0.0
    cap_w: float = 1.0 / 33
    reg_w: float = 1.0 / 33


@dataclass(frozen=True)
class SystemInfo:
    """One feeder: its folder, master file, the device counts the spec measured, its weights."""

    name: str            # PowerGym's env name: 13Bus, 34Bus, 123Bus, 8500Node
    folder: str          # folder under the systems directory
    master: str          # the daily master compiled by the environment
    nodes: int           # N: node voltages in the observation
    caps: int            # C
    regs: int            # R
    bats: int            # B
    weights: RewardWeights        # PowerGym's plain weights (what RobustZero uses)
    soc_weights: RewardWeights    # PowerGym's `_soc` variant

    @property
    def obs_dim(self) -> int:
        return self.nodes + self.caps + self.regs + 2 * self.bats


SYSTEMS: dict[str, SystemInfo] = {s.name: s for s in (
    SystemInfo("13Bus", "13Bus", "IEEE13Nodeckt_daily.dss", 41, 2, 3, 1,
               RewardWeights(10.0, 6 / 33), RewardWeights(10.0, 1 / 33, 20 / 33)),
    SystemInfo("34Bus", "34Bus", "ieee34Mod1_daily.dss", 95, 2, 6, 2,
               RewardWeights(1.0, 10 / 33), RewardWeights(1.0, 4 / 33, 500 / 33)),
    SystemInfo("123Bus", "123Bus", "IEEE123Master_daily.dss", 278, 4, 7, 4,
               RewardWeights(10.0, 7 / 33), RewardWeights(10.0, 5 / 33, 500 / 33)),
    SystemInfo("8500Node", "8500-Node", "Master_daily.dss", 8531, 10, 12, 10,
               RewardWeights(1.0, 200 / 33), RewardWeights(1.0, 100 / 33, 10000 / 33)),
)}


def system_info(name: str) -> SystemInfo:
    """The SystemInfo for `name` (13Bus, 34Bus, 123Bus or 8500Node); a clear error otherwise."""
    try:
        return SYSTEMS[name]
    except KeyError:
        raise ValueError(f"unknown system {name!r}; known: {sorted(SYSTEMS)}") from None


def systems_dir() -> Path:
    """The folder holding 13Bus/, 34Bus/, 123Bus/ and 8500-Node/.

    Order: $RZ_POWERGYM_SYSTEMS, then the copy shipped in this package
    (rz_voltvar/data/powergym-systems/systems, PowerGym's files, MIT licence, see its SOURCE.md),
    then shared/data/powergym-systems/systems beside the repository. FileNotFoundError naming
    every place tried.
    """
    env = os.environ.get(DATA_ENV_VAR)
    if env:
        candidates = [Path(env)]
    else:
        here = Path(__file__).resolve().parent
        repo = here.parents[1]
        tail = Path("shared", "data", "powergym-systems", "systems")
        candidates = [here / "data" / "powergym-systems" / "systems", repo.parent / tail]
    for c in candidates:
        if (c / "34Bus").is_dir():
            return c
    raise FileNotFoundError(
        "IEEE feeder data not found; tried " + ", ".join(str(c) for c in candidates)
        + f" (set {DATA_ENV_VAR} to the folder holding 13Bus/, 34Bus/, 123Bus/, 8500-Node/)")


# ----- reading the DSS files ----------------------------------------------------------------
_REDIRECT = re.compile(r"^\s*(redirect|compile)\s+(\S+)", re.IGNORECASE)
_NEW_LOAD = re.compile(r"^\s*new\s+(?:object\s*=\s*)?load\.(\S+)", re.IGNORECASE)
_DAILY = re.compile(r"\bdaily\s*=\s*(\S+)", re.IGNORECASE)


def _logical_lines(path: Path) -> list[str]:
    """The file's commands with comments removed and `~` / `more` continuations joined."""
    out: list[str] = []
    for raw in path.read_text(errors="replace").splitlines():
        line = re.split(r"!|//", raw, maxsplit=1)[0].rstrip()
        if not line.strip():
            continue
        head = line.lstrip()
        if out and (head.startswith("~") or re.match(r"more\s", head, re.IGNORECASE)):
            rest = head[1:] if head.startswith("~") else head[4:]
            out[-1] += " " + rest.strip()
        else:
            out.append(line)
    return out


def load_shape_names(folder: Path, master: str, skip: str = "loadshape.dss") -> list[tuple[str, str]]:
    """(load name, daily loadshape name) for every load, in definition order (the order the
    engine lists them in: the master first, redirected files where they are redirected).

    Needed before the first compile: the masters redirect a `loadshape.dss` that must define
    every load's daily shape. The environment checks this list against the compiled circuit.
    """
    found: list[tuple[str, str]] = []

    def scan(path: Path, depth: int) -> None:
        if depth > 8:
            raise ValueError(f"redirects nested too deep at {path}")
        for line in _logical_lines(path):
            m = _REDIRECT.match(line)
            if m:
                target = m.group(2).strip("\"'[]()")
                if target.lower() != skip:
                    scan(path.parent / target, depth + 1)
                continue
            m = _NEW_LOAD.match(line)
            if m:
                d = _DAILY.search(line)
                if d is None:
                    raise ValueError(f"{path}: load {m.group(1)} has no daily= loadshape")
                found.append((m.group(1).lower(), d.group(1)))

    scan(folder / master, 0)
    if not found:
        raise ValueError(f"{folder / master}: no loads found")
    return found


@dataclass(frozen=True)
class Battery:
    """One row of Battery.csv (the battery is the Generator of that name)."""

    name: str
    max_kw: float
    pf: float
    max_kwh: float
    initial_kwh: float


def read_batteries(folder: Path) -> list[Battery]:
    """Battery.csv rows in file order; ValueError on a malformed file."""
    path = folder / "Battery.csv"
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    want = {"name", "max_kw", "pf", "max_kwh", "initial_kwh"}
    if not rows or not want <= set(rows[0]):
        raise ValueError(f"{path}: expected columns {sorted(want)}")
    bats = [Battery(r["name"].strip().lower(), float(r["max_kw"]), float(r["pf"]),
                    float(r["max_kwh"]), float(r["initial_kwh"])) for r in rows]
    for b in bats:
        if not (b.max_kw > 0 and b.max_kwh > 0 and 0 <= b.initial_kwh <= b.max_kwh and 0 < b.pf <= 1):
            raise ValueError(f"{path}: battery {b.name} has inconsistent values {b}")
    return bats
