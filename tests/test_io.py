"""granflow_fem.io: XDMF/HDF5 profile series round-trip through meshio and h5py, bit for bit
against the profiles written (also a series cut short by a killed writer, and one continued
after a restart); the progress line's exact bytes on a terminal and in a log."""

import io
import subprocess
import sys
import textwrap
import time
from xml.etree import ElementTree as ET
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest

from granflow_fem.io.xdmf import ProfileSeries, read_profile_series
from granflow_fem.io.console import Progress

KEYS = (0.0, 0.5, 2.25)


def fake_profiles(step: int) -> dict:
    """Profiles shaped like ChuteModel.profiles() on 11 nodes, whose xi (as on a yield-fitted
    mesh) and y~ move from step to step, with per-step numbers (depth, mdot*)."""
    xi = np.linspace(0.0, 1.0, 11) ** (1.5 + 0.1 * step)
    nu = 0.3 + 0.2 * xi + 0.01 * step
    y = np.concatenate([[0.0], np.cumsum(0.5 * (1 / nu[1:] + 1 / nu[:-1]) * np.diff(xi))]) * 3.0
    u = 1.0 + np.sqrt(xi) + step
    return dict(xi=xi, y_over_h=y / y[-1], y=y, nu=nu, u=u, u_star=u / 2.0,
                T=np.exp(-xi) / 7.0, normal_stress_collisional=1.0 - xi,
                normal_stress_frictional=0.1 * xi, v=np.sin(xi), depth=float(y[-1]),
                mdot=1.5 + step)


def meshio_steps(path: Path) -> tuple[np.ndarray, list, list[tuple[float, dict]]]:
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        points, cells = reader.read_points_cells()
        steps = [reader.read_data(k)[:2] for k in range(reader.num_steps)]
    return points, cells, steps


def test_three_steps_round_trip(tmp_path: Path) -> None:
    """meshio reads the shared mesh (node j at x = j) once and every step's own fields, y~ and
    the per-step numbers (constant point fields) among them; h5py the same."""
    path = tmp_path / "series.xdmf"
    written = [fake_profiles(i) for i in range(3)]
    with ProfileSeries(path) as series:
        for key, prof in zip(KEYS, written):
            series.write(key, prof)
    assert path.with_suffix(".h5").exists() and series.nodes == 11

    points, cells, steps = meshio_steps(path)
    assert cells[0].type == "line" and len(cells[0].data) == 10
    np.testing.assert_array_equal(points[:, 0], np.arange(11))
    np.testing.assert_array_equal(points[:, 1:], 0.0)
    assert [t for t, _ in steps] == list(KEYS)
    for (_, data), prof in zip(steps, written):
        assert set(data) == set(prof)
        for name in ("xi", "y", "nu", "u", "u_star", "T", "v", "normal_stress_frictional"):
            np.testing.assert_array_equal(data[name], prof[name])
        np.testing.assert_array_equal(data["mdot"], np.full(11, prof["mdot"]))

    back = read_profile_series(path)
    assert [k for k, _ in back] == list(KEYS)
    for (_, data), prof in zip(back, written):
        np.testing.assert_array_equal(data["y"], prof["y"])
        np.testing.assert_array_equal(data["T"], prof["T"])
        assert data["depth"] == prof["depth"] and type(data["mdot"]) is float
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        topo = f["mesh/topology"][()]
        assert topo.shape == (10, 2)
        np.testing.assert_array_equal(topo[:, 1] - topo[:, 0], 1)
        assert f["step_2"].attrs["mdot"] == written[2]["mdot"]


def test_one_mesh_per_series(tmp_path: Path) -> None:
    """A step of another node count is refused (meshio would misread it); a series continued
    before its first step starts a new mesh."""
    path = tmp_path / "series.xdmf"
    with ProfileSeries(path) as series:
        series.write(0.0, fake_profiles(0))
        other = {k: v[:7] if np.ndim(v) else v for k, v in fake_profiles(1).items()}
        with pytest.raises(ValueError, match="a step of 7 nodes on a series of 11"):
            series.write(1.0, other)
    with ProfileSeries(path, keep=-1.0) as series:
        assert series.keys == [] and series.nodes is None
        series.write(0.0, other)
    points, _, steps = meshio_steps(path)
    assert len(points) == 7 and len(steps) == 1


def test_partial_series_readable(tmp_path: Path) -> None:
    """A process that dies after two writes (no close) leaves a readable two-step series."""
    path = tmp_path / "crash.xdmf"
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_io import fake_profiles
        from granflow_fem.io.xdmf import ProfileSeries
        series = ProfileSeries({str(path)!r})
        series.write(1, fake_profiles(0))
        series.write(2, fake_profiles(1))
        os._exit(3)                                   # no close(), no cleanup
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert run.returncode == 3, run.stderr
    _, _, steps = meshio_steps(path)
    assert [t for t, _ in steps] == [1.0, 2.0]
    np.testing.assert_array_equal(steps[1][1]["u"], fake_profiles(1)["u"])

    # and in-process, while the series is still open
    series = ProfileSeries(tmp_path / "open.xdmf")
    series.write(7, fake_profiles(2))
    _, _, steps = meshio_steps(series.path)
    assert steps[0][0] == 7.0
    np.testing.assert_array_equal(steps[0][1]["nu"], fake_profiles(2)["nu"])
    series.close()
    with pytest.raises(ValueError):
        series.write(8, fake_profiles(0))


def test_step_values_and_bare_h5_name(tmp_path: Path, monkeypatch) -> None:
    """Every Attribute is Center="Node" (meshio refuses "Grid"), the per-step numbers among
    them; HDF5 DataItems name the .h5 by its bare name, resolved next to the .xdmf (read from
    another working directory)."""
    path = tmp_path / "sub" / "run.xdmf"
    written = [fake_profiles(i) for i in range(3)]
    with ProfileSeries(path) as series:
        for key, prof in zip(KEYS, written):
            series.write(key, prof)
    root = ET.parse(path).getroot()
    grids = [g for g in root.iter("Grid") if g.get("GridType") == "Uniform"]
    assert len(grids) == 3
    for grid, prof in zip(grids, written):
        atts = {a.get("Name"): a.get("Center") for a in grid.iter("Attribute")}
        assert atts == dict.fromkeys(prof, "Node")
        refs = [d.text for d in grid.iter("DataItem") if d.get("Format") == "HDF"]
        assert sorted(r for r in refs if "/mesh/" in r) == ["run.h5:/mesh/geometry",
                                                          "run.h5:/mesh/topology"]
        assert all(r.startswith("run.h5:/" + grid.get("Name") + "/") for r in refs
                   if "/mesh/" not in r)
    monkeypatch.chdir(tmp_path)
    back = read_profile_series(Path("sub") / "run.xdmf")
    for (_, data), prof in zip(back, written):
        assert data["depth"] == prof["depth"] and data["mdot"] == prof["mdot"]
        np.testing.assert_array_equal(data["nu"], prof["nu"])
    _, _, steps = meshio_steps(Path("sub") / "run.xdmf")
    np.testing.assert_array_equal(steps[2][1]["depth"], np.full(11, written[2]["depth"]))


def test_continue_a_series_after_a_restart(tmp_path: Path) -> None:
    """keep=t continues a series: steps up to t stay, later ones (to be redone) go."""
    path = tmp_path / "run.xdmf"
    with ProfileSeries(path) as series:
        for key in KEYS:
            series.write(key, fake_profiles(int(key)))
    with ProfileSeries(path, keep=KEYS[1]) as series:
        assert series.keys == list(KEYS[:2]) and series.nodes == 11
        series.write(3.0, fake_profiles(2))
    back = read_profile_series(path)
    assert [k for k, _ in back] == [*KEYS[:2], 3.0]
    np.testing.assert_array_equal(back[2][1]["u"], fake_profiles(2)["u"])
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        assert sorted(f) == ["mesh", "step_0", "step_1", "step_2"]
    _, _, steps = meshio_steps(path)
    np.testing.assert_array_equal(steps[2][1]["y"], fake_profiles(2)["y"])


def test_progress_line() -> None:
    """On a terminal the line is rewritten in place and cleared; off a terminal full lines;
    ``ticking`` reports the elapsed time of a block."""
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Terminal()
    progress = Progress(tty, interval=0.0)
    progress.update("step 1")
    progress.update("step 2")
    progress.done()
    assert tty.getvalue() == "\r\033[Kstep 1\r\033[Kstep 2\r\033[K"
    log = io.StringIO()
    with Progress(log, every=0.0).ticking("solving"):
        time.sleep(1.5)
    assert log.getvalue() == "solving, 1 s\n"
