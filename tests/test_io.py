"""granflow_fem.io: XDMF/HDF5 profile series round-trip through meshio and h5py."""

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


def fake_profiles(step: int, scalars: bool = False) -> dict:
    """Profiles shaped like ChuteModel.profiles(), a different node count per step; with
    ``scalars`` also per-step numbers (meshio's TimeSeriesReader refuses their Center="Grid"
    attributes, so the meshio checks go without them)."""
    n = 11 + 4 * step
    xi = np.linspace(0.0, 1.0, n) ** 1.5
    nu = 0.3 + 0.2 * xi + 0.01 * step
    y = np.concatenate([[0.0], np.cumsum(0.5 * (1 / nu[1:] + 1 / nu[:-1]) * np.diff(xi))]) * 3.0
    u = 1.0 + np.sqrt(xi) + step
    return dict(xi=xi, y_over_h=y / y[-1], y=y, nu=nu, u=u, u_star=u / 2.0,
                T=np.exp(-xi) / 7.0, normal_stress_collisional=1.0 - xi,
                normal_stress_frictional=0.1 * xi, v=np.sin(xi),
                **({"depth": float(y[-1]), "mdot": 1.5 + step} if scalars else {}))


def meshio_steps(path: Path) -> list[tuple[float, dict]]:
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        points, cells = reader.read_points_cells()
        steps = [reader.read_data(k)[:2] for k in range(reader.num_steps)]
    return points, cells, steps


def test_three_steps_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "series.xdmf"
    written = [fake_profiles(i) for i in range(3)]
    with ProfileSeries(path) as series:
        for key, prof in zip(KEYS, written):
            series.write(key, prof)
    assert path.with_suffix(".h5").exists()

    points, cells, steps = meshio_steps(path)
    # meshio reads one mesh (the first grid's): a line mesh along x = y~
    assert cells[0].type == "line" and len(cells[0].data) == len(written[0]["y"]) - 1
    np.testing.assert_array_equal(points[:, 0], written[0]["y"])
    np.testing.assert_array_equal(points[:, 1:], 0.0)
    assert [t for t, _ in steps] == list(KEYS)
    for (_, data), prof in zip(steps, written):
        for name in ("xi", "y", "nu", "u", "u_star", "T", "v", "normal_stress_frictional"):
            np.testing.assert_array_equal(data[name], prof[name])

    # each step has its own geometry (h5py)
    back = read_profile_series(path)
    assert [k for k, _ in back] == list(KEYS)
    for (_, data), prof in zip(back, written):
        np.testing.assert_array_equal(data["y"], prof["y"])
        np.testing.assert_array_equal(data["T"], prof["T"])
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        topo = f["step_2/topology"][()]
        assert topo.shape == (len(written[2]["y"]) - 1, 2)
        np.testing.assert_array_equal(topo[:, 1] - topo[:, 0], 1)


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


def test_step_values_are_grid_attributes(tmp_path: Path, monkeypatch) -> None:
    """Per-step numbers are Center="Grid" attributes with inline values (ParaView's field
    data) and HDF5 attributes; HDF5 DataItems name the .h5 by its bare name, resolved next to
    the .xdmf (read from another working directory)."""
    path = tmp_path / "sub" / "run.xdmf"
    written = [fake_profiles(i, scalars=True) for i in range(3)]
    with ProfileSeries(path) as series:
        for key, prof in zip(KEYS, written):
            series.write(key, prof)
    root = ET.parse(path).getroot()
    grids = [g for g in root.iter("Grid") if g.get("GridType") == "Uniform"]
    assert len(grids) == 3
    for grid, prof in zip(grids, written):
        values = {a.get("Name"): float(a.find("DataItem").text) for a in grid.iter("Attribute")
                  if a.get("Center") == "Grid"}
        assert values == {"depth": prof["depth"], "mdot": prof["mdot"]}
        refs = [d.text for d in grid.iter("DataItem") if d.get("Format") == "HDF"]
        assert refs and all(r.startswith("run.h5:/" + grid.get("Name") + "/") for r in refs)
    monkeypatch.chdir(tmp_path)
    back = read_profile_series(Path("sub") / "run.xdmf")
    for (_, data), prof in zip(back, written):
        assert data["depth"] == prof["depth"] and data["mdot"] == prof["mdot"]
        np.testing.assert_array_equal(data["nu"], prof["nu"])


def test_continue_a_series_after_a_restart(tmp_path: Path) -> None:
    """keep=t continues a series: steps up to t stay, later ones (to be redone) go."""
    path = tmp_path / "run.xdmf"
    with ProfileSeries(path) as series:
        for key in KEYS:
            series.write(key, fake_profiles(int(key)))
    with ProfileSeries(path, keep=KEYS[1]) as series:
        assert series.keys == list(KEYS[:2])
        series.write(3.0, fake_profiles(2))
    back = read_profile_series(path)
    assert [k for k, _ in back] == [*KEYS[:2], 3.0]
    np.testing.assert_array_equal(back[2][1]["u"], fake_profiles(2)["u"])
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        assert sorted(f) == ["step_0", "step_1", "step_2"]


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
