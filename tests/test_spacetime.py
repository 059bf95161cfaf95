"""The space-time output of a transient (granflow_fem.spacetime): the (t~, y~) mesh written by
meshio holds, point for point, the profiles of the run; matplotlib draws it (a log t~ axis when
the run spans decades); and
`granflow transient --spacetime FILE` writes it."""

from __future__ import annotations

import json

import meshio
import numpy as np
import pytest

from granflow_fem.io.spacetime import (LOG_DECADES, log_time, render_spacetime, spacetime_figure,
                                       spacetime_mesh, write_spacetime)


@pytest.fixture(scope="module")
def frames(coarse) -> list:
    """(t~, profiles) of a closed chute at the Table 3 hold-up, relaxing from rest (60 cells):
    the layer dilates and deepens, so y~ and every field change with time."""
    from granflow_fem.chute.transient import Transient
    from granflow_fem.discretize.model import ChuteModel
    from granflow_fem.solvers.timestep import StepPolicy

    flow = Transient(ChuteModel(coarse.params, coarse.disc))
    flow.rest(coarse.values["holdup"])
    out = [(0.0, flow.model.profiles())]
    flow.run("bdf2", t_final=40.0, until_steady=False, policy=StepPolicy(dt=1e-2, dt_max=2.0),
             on_step=lambda rec: out.append((rec.t, flow.model.profiles())))
    return out


@pytest.mark.parametrize("suffix", [".vtu", ".xdmf"])
def test_the_file_holds_the_profiles_written(frames, tmp_path, suffix) -> None:
    path = tmp_path / "sub" / f"run{suffix}"
    write_spacetime(path, frames)
    mesh = meshio.read(path)
    nodes, count = len(frames[0][1]["xi"]), len(frames)
    assert mesh.points.shape == (count * nodes, 3)
    quads = mesh.get_cells_type("quad")
    assert quads.shape == ((count - 1) * (nodes - 1), 4)
    expected = {k for k, v in frames[0][1].items() if np.shape(v) == (nodes,)} | {"t"}
    assert {"nu", "u", "u_star", "T", "y", "xi"} <= expected == set(mesh.point_data)
    for k in (0, count // 2, count - 1):                # first, middle and last frame
        t, profiles = frames[k]
        rows = slice(k * nodes, (k + 1) * nodes)
        np.testing.assert_array_equal(mesh.points[rows, 0], t)
        np.testing.assert_allclose(mesh.points[rows, 1], profiles["y"], rtol=1e-15)
        for name in expected - {"t"}:
            np.testing.assert_allclose(mesh.point_data[name][rows], profiles[name], rtol=1e-15)
    # the layer really moves: the depth and T* at the plane change along the run
    assert frames[-1][1]["y"][-1] != pytest.approx(frames[0][1]["y"][-1], rel=1e-3)
    assert frames[-1][1]["T"][0] > 10 * frames[0][1]["T"][0]
    # every quad has positive area in (t~, y~) (points counter-clockwise)
    p = mesh.points[quads][:, :, :2]
    area = 0.5 * np.sum(p[:, :, 0] * np.roll(p[:, :, 1], -1, axis=1)
                        - np.roll(p[:, :, 0], -1, axis=1) * p[:, :, 1], axis=1)
    assert np.all(area > 0)


def test_frames_must_move_forward_in_time(frames) -> None:
    with pytest.raises(ValueError, match="increase"):
        spacetime_mesh([frames[1], frames[0]])
    with pytest.raises(ValueError, match="at least two"):
        spacetime_mesh([frames[0], frames[0]])       # a repeated time replaces its predecessor
    with pytest.raises(ValueError, match="extension"):
        write_spacetime("run.nosuchformat", frames)


def test_render_off_screen(frames, tmp_path) -> None:
    from PIL import Image

    png = render_spacetime(spacetime_mesh(frames), tmp_path / "st.png", size=(800, 600))
    image = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    assert image.shape == (600, 800, 3)
    background = np.all(image > 250, axis=2)
    assert 0.1 < 1 - background.mean() < 0.9                # something drawn, not everything
    colours = np.unique(image.reshape(-1, 3).astype(int) // 8, axis=0)
    assert len(colours) > 50                                 # colour maps, not a flat fill


def test_time_axis_log_beyond_two_decades(frames) -> None:
    times = np.array([t for t, _ in frames])
    assert times[0] == 0.0 and np.log10(times[-1] / times[1]) > LOG_DECADES   # from rest
    assert log_time(times) and not log_time(np.linspace(1249.0, 1549.0, 50))
    assert not log_time(np.array([0.0, 1.0, 10 ** LOG_DECADES]))           # the threshold
    fig = spacetime_figure(spacetime_mesh(frames), fields=("nu", "T", "u_star"))
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert len(panels) == 3 and all(ax.get_xscale() == "log" for ax in panels)
    assert panels[0].get_xlim() == pytest.approx((times[1], times[-1]))     # t~ = 0 at t_1
    late = spacetime_mesh([f for f in frames if f[0] >= 10.0])              # under a decade
    assert all(ax.get_xscale() == "linear" for ax in spacetime_figure(late).axes)


def test_cli_spacetime(coarse, capsys, tmp_path) -> None:
    from granflow_fem.app.main import main

    path = tmp_path / "run.vtu"
    status = main(["transient", "--holdup", f"{coarse.values['holdup']}", "--cells", "60",
                   "--t-final", "5", "--every", "3", "--spacetime", str(path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert status == 0 and out["spacetime"] == str(path)
    mesh = meshio.read(path)
    times = np.unique(mesh.point_data["t"])
    assert times[0] == 0.0 and times[-1] == pytest.approx(out["t_final"], rel=1e-12)
    assert out["steps"] // 3 + 1 <= len(times) <= out["steps"] // 3 + 2
    last = mesh.point_data["y"][mesh.point_data["t"] == times[-1]]
    assert last[-1] == pytest.approx(out["depth"], rel=1e-3)   # trapezoid y~ vs int H/nu dxi


def test_cli_spacetime_bad_format_exits_2(capsys, tmp_path) -> None:
    from granflow_fem.app.main import main

    status = main(["transient", "--holdup", "3", "--t-final", "1",
                   "--spacetime", str(tmp_path / "run.abc")])
    err = capsys.readouterr().err
    assert status == 2 and "--spacetime" in err and "run.abc" in err
    assert not (tmp_path / "run.abc").exists()


def test_cli_run_without_a_step_writes_no_spacetime(coarse, capsys, tmp_path) -> None:
    from granflow_fem.app.main import main

    path = tmp_path / "run.vtu"        # a start so rough that no step is taken
    main(["transient", "--holdup", f"{coarse.values['holdup']}", "--cells", "60", "--t-final",
          "1", "--perturb", "100", "--spacetime", str(path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["steps"] == 0 and "step size" in out["reason"]
    assert out["spacetime"] is None and not path.exists()
