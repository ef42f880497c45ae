"""rz_voltvar load profiles and isolation: the sorted shape-file order, PowerGym's block layout,
the hour indexing seen by the engine, the 8500-node substitute, the DSS file scan, and
per-instance engines and work folders (also across processes)."""
from __future__ import annotations

import multiprocessing as mp
import os

import numpy as np
import pytest

from rz_voltvar.actions import from_levels
from rz_voltvar.env import VoltVarEnv
from rz_voltvar.loadprofiles import (SUBSTITUTE_8500, block_layout, build_profiles, loadshape_dss,
                                     shape_files)
from rz_voltvar.systems import load_shape_names, systems_dir


def test_shape_files_are_sorted_and_filtered():
    names = [p.name for p in shape_files(systems_dir() / "123Bus" / "loadshape")]
    assert names == ["LoadShape1.CSV", "LoadShape2.CSV", "LoadShape3.CSV", "PaperLoadShape.csv"]
    assert shape_files(systems_dir() / "8500-Node" / "loadshape") == []


@pytest.mark.parametrize("system,folder,loads,episodes", [
    ("13Bus", "13Bus", 15, 73), ("34Bus", "34Bus", 68, 16), ("123Bus", "123Bus", 91, 16),
    ("8500Node", "8500-Node", 1177, 16)])
def test_episode_counts(system, folder, loads, episodes):
    p = build_profiles(systems_dir(), system, folder, loads)
    assert p.values.shape == (episodes, loads, 24)
    assert p.substitute == (system == "8500Node")
    assert (SUBSTITUTE_8500 in p.source) == p.substitute


def test_block_layout_is_powergyms():
    series = np.arange(24 * 3 * 2 + 7, dtype=float)        # 2 loads, 3 episodes, 7 rows spare
    v = block_layout(series, 2)
    assert v.shape == (3, 2, 24)
    E = 3
    for e in range(3):
        for k in range(2):
            np.testing.assert_array_equal(v[e, k], series[24 * E * k + 24 * e:][:24])
    cycled = block_layout(np.arange(48.0), 3, episodes=2)    # 2 days cycled to 3 loads x 2 days
    np.testing.assert_array_equal(cycled[1, 2], np.arange(24.0, 48.0))  # day (2*2 + 1) mod 2
    with pytest.raises(ValueError, match="fewer than one day"):
        block_layout(np.arange(30.0), 2)


def test_substitute_8500_days():
    p = build_profiles(systems_dir(), "8500Node", "8500-Node", 1177)
    src = build_profiles(systems_dir(), "123Bus", "123Bus", 1).values.reshape(-1, 24)  # 1460 days
    assert src.shape == (1460, 24)
    for e, k in [(0, 0), (15, 0), (3, 1176), (7, 500)]:
        np.testing.assert_array_equal(p.values[e, k], src[(k * 16 + e) % 1460])


def test_the_engine_sees_row_t_minus_1_at_step_t():
    env = VoltVarEnv("13Bus", profile=5)
    env.reset(seed=0)
    k = [name for name, _ in env.circuit.loads].index("671")
    mult = env.profiles.values[5, k]
    ckt = env.circuit.ckt
    ckt.LoadShapes.Name = env.circuit.shape_names[k]
    np.testing.assert_array_equal(np.asarray(ckt.LoadShapes.Pmult), mult)
    for t in range(1, 4):
        env.step(from_levels("hybrid", [1, 1], [16] * 3, [16]))
        ckt.SetActiveElement("Load.671")
        # Model 1 (constant P) inside the voltage band: the load draws nominal kW x multiplier
        # (to the solver's tolerance), and the neighbouring rows are clearly different
        kw = ckt.ActiveCktElement.TotalPowers[0]
        assert kw == pytest.approx(1155 * mult[t - 1], rel=1e-4)
        assert abs(kw - 1155 * mult[t]) > 1e-3 * kw
    env.close()


def test_loadshape_text_round_trips_every_float():
    day = np.array([[0.1, 1 / 3] + [0.5] * 22])
    text = loadshape_dss(["loadshape_x"], day)
    values = [float(x) for x in text.split("mult=[")[1].split("]")[0].split()]
    assert values == day[0].tolist() and "npts=24 sinterval=3600" in text
    with pytest.raises(ValueError, match="shape"):
        loadshape_dss(["a", "b"], day)


def test_dss_scan_follows_redirects_comments_and_continuations(tmp_path):
    (tmp_path / "m.dss").write_text(
        "Clear\n! New Load.commented daily=no\nredirect loadshape.dss\n"
        "New Load.A bus1=x kW=1 daily=ls_A   ! trailing comment\nRedirect  sub.DSS\n")
    (tmp_path / "sub.DSS").write_text("New Load.b bus1=y kW=2\n~ daily=ls_b\n// New Load.c\n")
    assert load_shape_names(tmp_path, "m.dss") == [("a", "ls_A"), ("b", "ls_b")]
    (tmp_path / "bad.dss").write_text("New Load.z bus1=y kW=2\n")
    with pytest.raises(ValueError, match="no daily= loadshape"):
        load_shape_names(tmp_path, "bad.dss")


def test_each_env_has_its_own_engine_and_folder():
    a, b = VoltVarEnv("34Bus", profile=1), VoltVarEnv("34Bus", profile=2)
    assert a.circuit.workdir != b.circuit.workdir
    solo = VoltVarEnv("34Bus", profile=1)
    act = [from_levels("hybrid", [t % 2, 1], [t] * 6, [16 + t % 3, 16]) for t in range(24)]
    a.reset(seed=0), b.reset(seed=0), solo.reset(seed=0)
    for t in range(24):        # interleaved with another instance vs alone: the same episode
        oa, ra, *_ = a.step(act[t])
        b.step(act[23 - t])
        os_, rs, *_ = solo.step(act[t])
        np.testing.assert_array_equal(oa, os_)
        assert ra == rs
    folder = a.circuit.workdir
    assert (folder / "loadshape.dss").is_file()
    assert not (systems_dir() / "34Bus" / "loadshape.dss").exists()   # data folder untouched
    a.close()
    a.close()                  # idempotent
    assert not folder.exists()
    b.close()
    solo.close()


def _episode_in_subprocess(seed: int) -> tuple[int, list[float], str]:
    env = VoltVarEnv("34Bus")
    _, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    rewards = [env.step(env.action_space.sample())[1] for _ in range(24)]
    folder = str(env.circuit.workdir)
    env.close()
    return info["profile"], rewards, folder


def test_parallel_processes_do_not_share_files():
    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        results = pool.map(_episode_in_subprocess, [4, 4])
    assert results[0][:2] == results[1][:2]
    assert results[0][2] != results[1][2]
    here = _episode_in_subprocess(4)
    assert here[:2] == results[0][:2]
    assert all(not os.path.exists(r[2]) for r in results)
