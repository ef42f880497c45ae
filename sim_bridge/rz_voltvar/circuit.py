"""One feeder inside its own OpenDSS engine (dss-python): compile, device writes, solve, and the
bulk reads the environment needs. No reward or action logic lives here.

Isolation: every Circuit has its own DSS context (`DSS.NewContext()`, so several circuits in one
process do not share an engine) and its own work folder (a fresh `tempfile.mkdtemp`, removed on
close or garbage collection). The folder holds symlinks to the system's files, a copy of the
master and the per-reset `loadshape.dss`; the read-only data folder is never written. The engine
is told not to change the process's working directory.

Voltage order (fixed): buses in `ActiveCircuit.AllBusNames` order, and within a bus the phases
sorted (1, 2, 3). It is read in bulk (`AllBusVmagPu`, internal node order) and permuted with an
index computed once from `AllNodeNames`; a per-bus Python loop costs as much as the 8500-node
solve.
"""
from __future__ import annotations

import shutil
import tempfile
import weakref
from pathlib import Path

import numpy as np

from .systems import Battery, SystemInfo, load_shape_names, read_batteries

TAP_MIN, TAP_MAX, NUM_TAPS = 0.9, 1.1, 32
TAP_STEP = (TAP_MAX - TAP_MIN) / NUM_TAPS       # 0.00625 pu per tap index
REG_WINDING = 2                                 # the regulated side (active after compile)
SETUP_COMMANDS = ("Set Maxiterations=50", "Set Maxcontroliter=100", "vsource.source.enabled=yes",
                  "batchedit load..* enabled=yes", "Set ControlMode=off")


class CircuitError(RuntimeError):
    """The engine rejected a command or the compiled circuit is not the one expected."""


def _import_dss():
    try:
        import dss
    except ImportError as err:
        raise ImportError("the IEEE feeder environments need dss-python (sim_bridge/setup_venv.sh "
                          "installs the pinned version)") from err
    return dss


class Circuit:
    """A compiled feeder. Devices are addressed by position in `caps`, `regs`, `batteries`."""

    def __init__(self, info: SystemInfo, systems_dir: Path) -> None:
        dss = _import_dss()
        self.info = info
        self.folder = Path(systems_dir) / info.folder
        if not (self.folder / info.master).is_file():
            raise FileNotFoundError(f"{self.folder / info.master} does not exist")
        self.loads = load_shape_names(self.folder, info.master)   # (load, shape) in order
        self.shape_names = [shape for _, shape in self.loads]
        self.batteries: list[Battery] = read_batteries(self.folder)
        self.workdir = Path(tempfile.mkdtemp(prefix=f"rz-voltvar-{info.name}-"))
        self._cleanup = weakref.finalize(self, shutil.rmtree, str(self.workdir), True)
        for src in self.folder.iterdir():
            if src.name.lower() in ("loadshape.dss", info.master.lower()):
                continue
            try:
                (self.workdir / src.name).symlink_to(src)
            except OSError:
                (shutil.copytree if src.is_dir() else shutil.copy2)(src, self.workdir / src.name)
        shutil.copy2(self.folder / info.master, self.workdir / info.master)
        self.ctx = dss.DSS.NewContext()
        self.ctx.AllowChangeDir = False
        self.ctx.AllowForms = False
        self.caps: list[str] = []
        self.regs: list[str] = []
        self._perm: np.ndarray | None = None
        self.bus_starts: np.ndarray | None = None
        self.bus_names: list[str] = []

    # ----- engine commands --------------------------------------------------------------------
    def command(self, text: str) -> None:
        """Run one DSS command; CircuitError with the engine's message on failure."""
        try:
            self.ctx.Text.Command = text
        except Exception as err:  # dss.DSSException; the engine's message names the file/line
            raise CircuitError(f"{self.info.name}: `{text[:120]}` failed: {err}") from err

    def compile(self, loadshape_text: str) -> None:
        """Write loadshape.dss, compile the master, apply SETUP_COMMANDS; on the first compile
        find the devices and the voltage order, on every compile check the counts."""
        (self.workdir / "loadshape.dss").write_text(loadshape_text)
        self.command(f"compile [{self.workdir / self.info.master}]")
        for cmd in SETUP_COMMANDS:
            self.command(cmd)
        self.ckt = self.ctx.ActiveCircuit
        if self._perm is None:
            self._discover()
        elif self.ckt.NumNodes != len(self._perm):
            raise CircuitError(f"{self.info.name}: node count changed to {self.ckt.NumNodes}")

    def _discover(self) -> None:
        ckt, info = self.ckt, self.info
        names = lambda xs: [] if list(xs) == ["NONE"] else [x.lower() for x in xs]  # noqa: E731
        self.caps = names(ckt.Capacitors.AllNames)
        regulated, rc = set(), ckt.RegControls
        i = rc.First
        while i:
            regulated.add(rc.Transformer.lower())
            i = rc.Next
        self.regs = [t for t in names(ckt.Transformers.AllNames) if t in regulated]
        gens = set(names(ckt.Generators.AllNames))
        missing = [b.name for b in self.batteries if b.name not in gens]
        loads = names(ckt.Loads.AllNames)
        node_names = [n.lower() for n in ckt.AllNodeNames]
        self.bus_names = [b.lower() for b in ckt.AllBusNames]
        problems = []
        if missing:
            problems.append(f"Battery.csv names without a Generator: {missing}")
        if loads != [name for name, _ in self.loads]:
            problems.append("the compiled loads differ from the loads read from the files")
        for what, got, want in (("capacitors", len(self.caps), info.caps),
                                ("regulators", len(self.regs), info.regs),
                                ("batteries", len(self.batteries), info.bats),
                                ("nodes", len(node_names), info.nodes)):
            if got != want:
                problems.append(f"{got} {what}, expected {want}")
        if problems:
            raise CircuitError(f"{info.name}: unexpected circuit: " + "; ".join(problems))
        bus_index = {b: i for i, b in enumerate(self.bus_names)}
        keys = []
        for n in node_names:
            bus, _, phase = n.rpartition(".")
            keys.append((bus_index[bus], int(phase)))
        self._perm = np.array(sorted(range(len(keys)), key=keys.__getitem__), dtype=np.intp)
        bus_of = np.array([keys[i][0] for i in self._perm])
        if np.any(np.diff(bus_of) < 0):
            raise CircuitError(f"{info.name}: nodes are not grouped by bus")
        self.bus_starts = np.flatnonzero(np.r_[True, np.diff(bus_of) != 0])
        self.node_names = [node_names[i] for i in self._perm]

    # ----- devices ----------------------------------------------------------------------------
    def init_regulators(self, tap_index: int = NUM_TAPS) -> None:
        """MinTap 0.9, MaxTap 1.1, NumTaps 32 on the regulated winding, tap at `tap_index`."""
        tr = self.ckt.Transformers
        for name in self.regs:
            tr.Name = name
            tr.Wdg = REG_WINDING
            tr.MinTap, tr.MaxTap, tr.NumTaps = TAP_MIN, TAP_MAX, NUM_TAPS
            tr.Tap = tap_ratio(tap_index)

    def set_tap(self, i: int, index: int) -> None:
        tr = self.ckt.Transformers
        tr.Name = self.regs[i]
        tr.Wdg = REG_WINDING
        tr.Tap = tap_ratio(index)

    def set_cap(self, i: int, status: int) -> None:
        caps = self.ckt.Capacitors
        caps.Name = self.caps[i]
        caps.States = [int(status)]

    def set_battery_kw(self, i: int, kw: float) -> None:
        """Generator setpoint: kW, and kvar = kW / pf (PowerGym's formula, not kW * tan φ)."""
        gen = self.ckt.Generators
        gen.Name = self.batteries[i].name
        gen.kW = kw
        gen.kvar = kw / self.batteries[i].pf

    # ----- solving and reading ----------------------------------------------------------------
    def solve_no_control(self) -> bool:
        """Solve at the current hour without advancing the clock; True when converged."""
        self.ckt.Solution.SolveNoControl()
        return bool(self.ckt.Solution.Converged)

    def solve(self) -> bool:
        """Daily mode: advance the clock one hour, then solve; True when converged."""
        self.ckt.Solution.Solve()
        return bool(self.ckt.Solution.Converged)

    @property
    def hour(self) -> int:
        return int(self.ckt.Solution.Hour)

    def voltages(self) -> np.ndarray:
        """Node voltage magnitudes (pu) in the fixed order of the module docstring."""
        return np.asarray(self.ckt.AllBusVmagPu, dtype=np.float64)[self._perm]

    def losses_kw(self) -> float:
        return float(self.ckt.Losses[0]) / 1000.0

    def total_power_kw(self) -> float:
        """Power into the circuit at the source, kW (negative when the source supplies)."""
        return float(self.ckt.TotalPower[0])

    def battery_powers_kw(self) -> np.ndarray:
        """Each battery Generator's actual terminal power, kW (negative when discharging)."""
        ckt = self.ckt
        out = np.empty(len(self.batteries))
        for i, b in enumerate(self.batteries):
            ckt.SetActiveElement(f"Generator.{b.name}")
            out[i] = ckt.ActiveCktElement.TotalPowers[0]
        return out

    def close(self) -> None:
        """Free the engine's circuit and remove the work folder (idempotent)."""
        ctx = getattr(self, "ctx", None)
        if ctx is not None:
            try:
                ctx.ClearAll()
            except Exception:  # noqa: BLE001 - best effort at close
                pass
            self.ctx = None
        self._cleanup()


def tap_ratio(index: int) -> float:
    """Tap ratio of tap index 0..32: 0.9 + index * 0.00625."""
    return TAP_MIN + index * TAP_STEP
