"""Every XDMF file granflow writes, read by every reader the design names.

The files: a ProfileSeries written directly (per-step values, y~ and xi moving from step to
step), the --xdmf series of a transient that is steady at once (--from steady) and of one from
rest (with its --spacetime .xdmf), and a branch's marks series (figures.write_marks).  The
readers: meshio (``meshio.xdmf.TimeSeriesReader`` for the series, ``meshio.read`` for the
space-time mesh), pyvista, h5py and, where pvpython is installed, ParaView's Xdmf3ReaderS,
Xdmf3ReaderT and XDMFReader.  Each step must come back with its own y~, fields and per-step
values, to 1e-12, from every reader.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path
from xml.etree import ElementTree as ET

import h5py
import meshio
import numpy as np
import pytest

from granflow_fem.app import main as cli
from granflow_fem.io import figures
from granflow_fem.io.spacetime import spacetime_mesh
from granflow_fem.io.xdmf import ProfileSeries, read_profile_series
from test_figures import synthetic_branch
from test_io import fake_profiles

TOL = dict(rtol=1e-12, atol=1e-12)
Steps = list[tuple[float, dict]]
PVPYTHON = shutil.which("pvpython")
needs_paraview = pytest.mark.skipif(PVPYTHON is None, reason="pvpython (ParaView) not installed")

# Run by pvpython: per reader and time step, the point count, the range of "y" and of a named
# array, as one JSON line.
PARAVIEW_SCRIPT = """
import json, sys
from paraview import simple, servermanager
from vtkmodules.util.numpy_support import vtk_to_numpy

path, name = sys.argv[1:3]
out = {}
for reader in ("Xdmf3ReaderS", "Xdmf3ReaderT", "XDMFReader"):
    option = "FileNames" if reader == "XDMFReader" else "FileName"
    source = getattr(simple, reader)(**{option: [path]})
    values = source.TimestepValues
    times = list(values) if hasattr(values, "__len__") else [values]
    steps = []
    for t in times or [None]:
        source.UpdatePipeline() if t is None else source.UpdatePipeline(t)
        data = servermanager.Fetch(source)
        y = vtk_to_numpy(data.GetPointData().GetArray("y"))
        a = vtk_to_numpy(data.GetPointData().GetArray(name))
        steps.append(dict(t=t, points=data.GetNumberOfPoints(), y=[y.min(), y.max()],
                          value=[a.min(), a.max()]))
    simple.Delete(source)
    out[reader] = steps
print("RESULT " + json.dumps(out, default=float))
"""


# --- the readers ------------------------------------------------------------------------------
def check_meshio(path: Path, written: Steps) -> None:
    """TimeSeriesReader: the shared mesh (node j at x = j) and every step's fields."""
    n = len(written[0][1]["y"])
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        points, cells = reader.read_points_cells()
        steps = [reader.read_data(k) for k in range(reader.num_steps)]
    np.testing.assert_array_equal(points, np.column_stack([np.arange(n), np.zeros((n, 2))]))
    assert [c.type for c in cells] == ["line"]
    np.testing.assert_array_equal(cells[0].data, np.column_stack([np.arange(n - 1),
                                                                  np.arange(1, n)]))
    assert [t for t, _, _ in steps] == [key for key, _ in written]
    for (_, point_data, cell_data), (_, prof) in zip(steps, written):
        assert cell_data == {}
        assert set(point_data) == set(prof)
        for name, value in prof.items():
            np.testing.assert_allclose(point_data[name], np.broadcast_to(value, n), **TOL,
                                       err_msg=name)
    # meshio.read reads one mesh, never a series: its XDMF reader raises, and meshio.read then
    # exits (SystemExit) after printing the reason
    with pytest.raises(meshio.ReadError, match="Unknown section 'Grid'"):
        meshio.xdmf.read(path)
    with pytest.raises(SystemExit):
        meshio.read(path)


def check_pyvista(path: Path, written: Steps) -> None:
    import pyvista as pv

    reader = pv.get_reader(str(path))
    assert isinstance(reader, pv.XdmfReader)
    assert reader.time_values == [key for key, _ in written]
    for key, prof in written:
        reader.set_active_time_value(key)
        grid = reader.read()
        assert grid.n_points == len(prof["y"]) and grid.n_cells == len(prof["y"]) - 1
        for name, value in prof.items():
            np.testing.assert_allclose(grid.point_data[name],
                                       np.broadcast_to(value, grid.n_points), **TOL,
                                       err_msg=name)
    first = pv.read(path)                                     # pv.read: the first step
    np.testing.assert_allclose(first.point_data["y"], written[0][1]["y"], **TOL)


def check_h5py(path: Path, written: Steps) -> None:
    """The HDF5 file as the XDMF index names it, and read_profile_series."""
    grids = [g for g in ET.parse(path).getroot().iter("Grid") if g.get("GridType") == "Uniform"]
    assert [float(g.find("Time").get("Value")) for g in grids] == [k for k, _ in written]
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        assert f["mesh/geometry"].shape == (len(written[0][1]["y"]), 3)
        for grid, (key, prof) in zip(grids, written):
            for att in grid.iter("Attribute"):
                h5_file, dataset = att.find("DataItem").text.split(":")
                assert h5_file == path.with_suffix(".h5").name and att.get("Center") == "Node"
                name = att.get("Name")
                np.testing.assert_allclose(f[dataset][()], np.broadcast_to(prof[name],
                                           len(prof["y"])), **TOL, err_msg=name)
            group = f[grid.get("Name")]
            assert group.attrs["time"] == key
            for name, value in prof.items():
                if np.ndim(value) == 0:
                    assert group.attrs[name] == value, name
    back = read_profile_series(path)
    assert [k for k, _ in back] == [k for k, _ in written]
    for (_, data), (_, prof) in zip(back, written):
        assert set(data) == set(prof)
        for name, value in prof.items():
            assert np.ndim(data[name]) == np.ndim(value), name
            np.testing.assert_allclose(data[name], value, **TOL, err_msg=name)


def paraview(path: Path, name: str, tmp_path: Path) -> dict:
    """Per reader, per time step: points, (min, max) of y and of ``name`` (pvpython)."""
    script = tmp_path / "read_xdmf.py"
    script.write_text(PARAVIEW_SCRIPT)
    run = subprocess.run([PVPYTHON, str(script), str(Path(path).resolve()), name],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    line = next(s for s in run.stdout.splitlines() if s.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def check_paraview(path: Path, written: Steps, name: str, tmp_path: Path) -> None:
    """Each of ParaView's three XDMF readers: every step's time, point count, y~ range and
    per-step value ``name``."""
    found = paraview(path, name, tmp_path)
    assert set(found) == {"Xdmf3ReaderS", "Xdmf3ReaderT", "XDMFReader"}
    for reader, steps in found.items():
        assert len(steps) == len(written), reader
        for step, (key, prof) in zip(steps, written):
            assert step["t"] == key and step["points"] == len(prof["y"]), reader
            assert step["y"] == [prof["y"].min(), prof["y"].max()], reader
            assert step["value"] == [prof[name], prof[name]], reader


def check_series(path: Path, written: Steps, name: str, tmp_path: Path) -> None:
    check_meshio(path, written)
    check_pyvista(path, written)
    check_h5py(path, written)
    if PVPYTHON:
        check_paraview(path, written, name, tmp_path)


# --- the files --------------------------------------------------------------------------------
def test_profile_series(tmp_path: Path) -> None:
    """Three steps whose y~ and xi move, with per-step values (depth, mdot*)."""
    path = tmp_path / "series.xdmf"
    written = [(key, fake_profiles(i)) for i, key in enumerate((0.0, 0.5, 2.25))]
    with ProfileSeries(path) as series:
        for key, prof in written:
            series.write(key, prof)
    assert written[0][1]["y"][-1] != written[2][1]["y"][-1]
    check_series(path, written, "mdot", tmp_path)


def test_marks_series(tmp_path: Path) -> None:
    """figures.write_marks: Time = point number, the branch values as per-step values."""
    branch = synthetic_branch()
    _, path = figures.write_marks(tmp_path / "marks", branch)
    written = [(float(m.number), {**m.profiles, **{k: m.values[k] for k in
                                                    figures.BRANCH_COLUMNS}})
               for m in branch.marks]
    check_series(path, written, "depth", tmp_path)


def _transient(capsys, tmp_path: Path, *argv: str) -> tuple[dict, Steps, list[dict]]:
    """Run ``granflow transient`` on 20 cells with --xdmf and --csv; the JSON, the series as
    h5py reads it and the CSV rows."""
    xdmf, table = tmp_path / "run.xdmf", tmp_path / "run.csv"
    code = cli.main(["transient", "--holdup", "5", "--cells", "20", "--xdmf", str(xdmf),
                     "--csv", str(table), "--json", *argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    with open(table) as f:
        rows = list(csv.DictReader(f))
    return json.loads(out), read_profile_series(xdmf), rows


def _check_against_run(series: Steps, data: dict, rows: list[dict]) -> None:
    """The per-step values of the series are the run's: t = Time, depth, mdot*, hold-up as
    in the CSV row of that time (12 digits there) and, at the end, as in the JSON."""
    by_time = {float(r["t"]): r for r in rows}
    for key, prof in series:
        assert prof["t"] == key and prof["holdup"] == 5.0
        row = by_time.get(float(f"{key:.12g}"))
        if row is not None:
            for name in ("depth", "mdot"):
                assert prof[name] == pytest.approx(float(row[name]), rel=1e-10, abs=1e-14)
    assert series[-1][0] == data["t_final"]
    assert series[-1][1]["mdot"] == data["mdot"] and series[-1][1]["depth"] == data["depth"]


def test_steady_run_series(capsys, tmp_path: Path) -> None:
    """--from steady --until-steady: steady after one step; the series has the initial and the
    final profiles."""
    data, series, rows = _transient(capsys, tmp_path, "--from", "steady", "--until-steady")
    assert data["steady"] and len(series) == 2
    _check_against_run(series, data, rows)
    check_series(tmp_path / "run.xdmf", series, "mdot", tmp_path)


def test_transient_run_series_and_spacetime(capsys, tmp_path: Path) -> None:
    """From rest to t~ = 2, profiles every 3 steps: the --xdmf series and the --spacetime
    .xdmf (one (t~, y~) mesh over the same saved profiles)."""
    spacetime = tmp_path / "spacetime.xdmf"
    data, series, rows = _transient(capsys, tmp_path, "--t-final", "2", "--every", "3",
                                    "--spacetime", str(spacetime))
    assert len(series) >= 4 and series[0][0] == 0.0
    assert series[0][1]["y"][-1] != series[-1][1]["y"][-1]          # y~ moved
    _check_against_run(series, data, rows)
    check_series(tmp_path / "run.xdmf", series, "mdot", tmp_path)

    expected = spacetime_mesh(series)
    mesh = meshio.read(spacetime)
    np.testing.assert_allclose(mesh.points, expected.points, **TOL)
    np.testing.assert_array_equal(mesh.cells_dict["quad"], expected.cells_dict["quad"])
    assert set(mesh.point_data) == set(expected.point_data)
    for name, value in expected.point_data.items():
        np.testing.assert_allclose(mesh.point_data[name], value, **TOL, err_msg=name)

    import pyvista as pv

    grid = pv.from_meshio(mesh)        # pv.read: pyvista's XdmfReader needs Time values
    np.testing.assert_allclose(grid.points, expected.points, **TOL)
    np.testing.assert_allclose(grid.point_data["nu"], expected.point_data["nu"], **TOL)
    with h5py.File(spacetime.with_suffix(".h5"), "r") as f:
        item = ET.parse(spacetime).getroot().find(".//Geometry/DataItem").text
        np.testing.assert_allclose(f[item.split(":")[1]][()], expected.points, **TOL)
    if PVPYTHON:
        found = paraview(spacetime, "t", tmp_path)
        for reader, (step,) in found.items():
            assert step["points"] == len(expected.points), reader
            assert step["y"] == [expected.point_data["y"].min(),
                                 expected.point_data["y"].max()], reader
            assert step["value"] == [0.0, data["t_final"]], reader


@needs_paraview
def test_paraview_reads_a_growing_series(tmp_path: Path) -> None:
    """A series still being written (no close) is complete for ParaView after every write."""
    path = tmp_path / "open.xdmf"
    series = ProfileSeries(path)
    written = []
    for i, key in enumerate((1.0, 2.0)):
        written.append((key, fake_profiles(i)))
        series.write(key, written[-1][1])
        check_paraview(path, written, "depth", tmp_path)
