"""Daily load profiles: which shape files, in which order, how they are cut into 24-hour
episodes per load, the documented 8500-node substitute, and the loadshape.dss text.

Recipe (PowerGym's, with the file order fixed):
1. Shape files: every file in `<system>/loadshape/` whose lower-cased name contains "loadshape"
   and ends in ".csv", **sorted by file name** (Python string order; PowerGym used the unsorted
   os.listdir order). Single-column CSVs, no header, concatenated into one series.
2. E = floor(rows / (24 * L)) episodes for L loads (the loads in definition order).
3. Load k in episode e gets rows 24*E*k + 24*e ... + 23 (load k owns a contiguous block).
The values are per-unit multipliers of each load's own kW/kvar.

8500-node: its only shape file (bic_loadshape.csv) is missing from the data. If it is absent, a
substitute is used (SUBSTITUTE_8500 says what it is); if it is put into 8500-Node/loadshape/,
the recipe above applies to it unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HOURS = 24
SUBSTITUTE_EPISODES = 16
SUBSTITUTE_SOURCE_SYSTEM = "123Bus"
SUBSTITUTE_8500 = (
    "SUBSTITUTE load shapes (bic_loadshape.csv is missing from the data): the 123-bus shape "
    "files (LoadShape1-3.CSV + PaperLoadShape.csv, sorted, 35,040 hourly rows = 1,460 days) "
    f"cycled to {SUBSTITUTE_EPISODES} episodes x 1177 loads with PowerGym's block layout "
    "(load k, episode e -> day (k*16 + e) mod 1460), per-unit of each load's own kW/kvar. "
    "Not the upstream 8500-node profiles: 8500-node results are not comparable to the paper's.")


@dataclass(frozen=True)
class LoadProfiles:
    """Per-episode multipliers: `values[e, k, h]` for episode e, load k, hour-row h (0..23)."""

    values: np.ndarray
    source: str                  # "shipped: <files>" or the substitute's description
    files: tuple[str, ...] = field(default=())
    substitute: bool = False

    @property
    def num_episodes(self) -> int:
        return int(self.values.shape[0])


def shape_files(loadshape_dir: Path) -> list[Path]:
    """The shape files of step 1, sorted by name (empty if the folder does not exist)."""
    if not loadshape_dir.is_dir():
        return []
    return sorted((p for p in loadshape_dir.iterdir()
                   if p.is_file() and "loadshape" in p.name.lower() and p.name.lower().endswith(".csv")),
                  key=lambda p: p.name)


def read_series(files: list[Path]) -> np.ndarray:
    """The concatenated single-column series; ValueError on empty, non-numeric or non-finite data."""
    parts = []
    for f in files:
        try:
            col = np.loadtxt(f, dtype=np.float64, delimiter=",", ndmin=1)
        except ValueError as err:
            raise ValueError(f"{f}: not a single numeric column: {err}") from err
        if col.ndim != 1 or col.size == 0 or not np.all(np.isfinite(col)):
            raise ValueError(f"{f}: expected one column of finite numbers, got shape {col.shape}")
        parts.append(col)
    if not parts:
        raise ValueError("no load shape files")
    return np.concatenate(parts)


def block_layout(series: np.ndarray, num_loads: int, episodes: int | None = None) -> np.ndarray:
    """values[e, k, :] = series[24*E*k + 24*e : ... + 24] with E = rows // (24*L) (step 2-3).

    With `episodes` given, the series is cycled (repeated) to the 24*E*L rows needed.
    """
    if num_loads < 1:
        raise ValueError("num_loads must be >= 1")
    if episodes is None:
        episodes = len(series) // (HOURS * num_loads)
        if episodes < 1:
            raise ValueError(f"{len(series)} rows are fewer than one day for each of {num_loads} loads")
    need = HOURS * episodes * num_loads
    rows = np.resize(series, need) if len(series) < need else series[:need]
    return np.ascontiguousarray(rows.reshape(num_loads, episodes, HOURS).transpose(1, 0, 2))


def build_profiles(systems_dir: Path, system: str, folder: str, num_loads: int,
                   scale: float = 1.0) -> LoadProfiles:
    """The profiles of one system (the 8500-node substitute when its shape file is absent)."""
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"load_scale must be a positive number, not {scale}")
    files = shape_files(systems_dir / folder / "loadshape")
    if files:
        values = block_layout(read_series(files), num_loads) * scale
        return LoadProfiles(values, "shipped: " + ", ".join(f.name for f in files),
                            tuple(f.name for f in files), False)
    if system != "8500Node":
        raise FileNotFoundError(f"no load shape files in {systems_dir / folder / 'loadshape'}")
    src = shape_files(systems_dir / SUBSTITUTE_SOURCE_SYSTEM / "loadshape")
    values = block_layout(read_series(src), num_loads, SUBSTITUTE_EPISODES) * scale
    return LoadProfiles(values, SUBSTITUTE_8500,
                        tuple(f"{SUBSTITUTE_SOURCE_SYSTEM}/{f.name}" for f in src), True)


def loadshape_dss(shape_names: list[str], day: np.ndarray) -> str:
    """loadshape.dss for one episode: one 24-point hourly Loadshape per load.

    The multipliers are written inline with repr() (exact round trip of each float) rather than
    as one CSV per load and episode; the engine sees the same values.
    """
    if day.shape != (len(shape_names), HOURS):
        raise ValueError(f"day has shape {day.shape}, expected {(len(shape_names), HOURS)}")
    lines = [f"New Loadshape.{name} npts={HOURS} sinterval=3600 mult=[{' '.join(map(repr, row))}]"
             for name, row in zip(shape_names, day.tolist())]
    return "\n".join(lines) + "\n"
