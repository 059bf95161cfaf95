"""Steady branches: Fig 7a through both folds, Fig 6a to its asymptote, parameter branches.

The paper (section 4, Fig 7a) gives the shape: mdot* rises to a maximum, falls to a minimum and
then rises monotonically, the curve folding back in h/d as well.  Fold locations have no printed
values, so they are checked by their definition (extrema of h/d along the branch, a vanishing
parameter component of the tangent, a direct solve of the extended fold system) and by mesh
convergence (N and 2N cells, P1 and P2, must agree to 1e-5, issue 3).  The collisional branch
(Fig 6a) peaks and then falls to mdot* = 0 at a finite depth below Haff's dense limit.
"""

import csv
import json
import math

import pytest

from granflow_fem.physics.analytic import haff
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.app.main import main
from granflow_fem.solvers.continuation import Event, Point
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

COLUMNS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean", "nu_surface")


def test_fig7a_branch_has_both_folds_and_extrema(tmp_path, capsys) -> None:
    out = tmp_path / "branch.csv"
    assert main(["branch", "--plane", "smooth", "--theta", "15", "--theory",
                 "frictional-collisional", "--from", "1", "--to", "30", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader(open(out)))
    assert summary["points"] == len(rows) > 20
    assert all(key in rows[0] for key in COLUMNS)
    depth = [float(r["depth"]) for r in rows]
    mdot = [float(r["mdot"]) for r in rows]
    assert depth[0] == pytest.approx(1.0, abs=1e-9) and depth[-1] > 30.0

    # S-shape: h/d turns back twice along the CSV, and the located folds are those turns
    turns = [i for i in range(1, len(depth) - 1)
             if (depth[i] - depth[i - 1]) * (depth[i + 1] - depth[i]) < 0]
    assert len(turns) == 2
    upper, lower = (f["depth"] for f in summary["folds"])
    assert upper >= max(depth[: turns[1]]) and lower <= min(depth[turns[0]: turns[1] + 2])
    assert lower < upper

    # mdot*: a maximum, then a minimum (paper Fig 7a), each extremal among the CSV points
    (kmax, vmax), (kmin, vmin) = ((e["kind"], e["mdot"]) for e in summary["mdot_extrema"])
    assert (kmax, kmin) == ("max", "min")
    assert vmax >= max(mdot[: turns[1]]) and vmin <= min(mdot[turns[0]: turns[1] + 2])
    assert vmin < vmax < mdot[-1]


_REGIONS: dict = {}


def fold_region(cells: int, degree: int = 2, points: int = 30):
    """The Fig 7a branch from h/d = 3.5 through both folds and the mdot* minimum (at least
    ``points`` points): (chute, points, events), computed once per mesh."""
    key = (cells, degree)
    if key not in _REGIONS:
        chute = SteadyStates(make_parameters("smooth", "frictional-collisional", theta=15.0),
                      Discretization(cells=cells, degree=degree))
        found: list[Point] = []
        events: list[Event] = []
        for item in chute.branch(3.5, 8.0):
            (events if isinstance(item, Event) else found).append(item)
            if any(e.kind == "min" for e in events) and len(found) >= points:
                break
        _REGIONS[key] = (chute, found, events)
    return _REGIONS[key]


def _folds(cells: int, degree: int = 2) -> list[float]:
    return [e.point.values["depth"] for e in fold_region(cells, degree)[2] if e.kind == "fold"]


def test_fold_locations_are_mesh_converged() -> None:
    N = Discretization().cells
    coarse, fine, p1 = _folds(N), _folds(2 * N), _folds(4 * N, degree=1)
    assert len(coarse) == len(fine) == len(p1) == 2
    for a, b, c in zip(coarse, fine, p1):
        assert abs(a - b) / b < 1e-5          # N and 2N P2 cells (measured 3e-8)
        assert abs(c - b) / b < 1e-5          # P1 on 4N cells and P2 on 2N (measured 1e-6)


def test_folds_satisfy_the_fold_condition() -> None:
    """At a located fold dh/ds vanishes, and Newton on the extended fold system (R = 0, t_lam = 0)
    started there moves the fold depth by less than 1e-8 relative."""
    chute, _, events = fold_region(Discretization().cells)
    _, cont = chute.system("depth")
    folds = [e.point for e in events if e.kind == "fold"]
    assert len(folds) == 2
    for fold in folds:
        assert abs(fold.tangent[-1]) < 1e-8
        direct = cont.fold_newton(fold)
        assert abs(direct.tangent[-1]) < 1e-8
        assert abs(direct.X[-1] - fold.X[-1]) / fold.X[-1] < 1e-8


def test_resume_continues_an_interrupted_branch(tmp_path, capsys) -> None:
    """Interrupted between the folds (--max-points), --resume gives the uninterrupted branch."""
    _, points, events = fold_region(Discretization().cells)
    out = tmp_path / "b.csv"
    args = ["branch", "--from", "3.5", "--to", "8", "--out", str(out), "--json"]
    assert main(args + ["--max-points", "15"]) == 3           # incomplete: stopped before --to
    first = json.loads(capsys.readouterr().out)
    assert first["points"] == 15 and first["completed"] is False
    assert len(first["folds"]) == 1                       # the upper fold, before the stop
    with open(out, "a") as f:                             # a row the checkpoint did not see
        f.write("1,2,3,4,5,6,7,8,9\n")
    assert main(args + ["--resume", "--max-points", "30"]) == 3
    second = json.loads(capsys.readouterr().out)
    assert second["points"] == 30
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == 30
    for row, point in zip(rows, points):
        for key in COLUMNS:
            assert float(row[key]) == pytest.approx(point.values[key], rel=1e-10, abs=1e-12)
    folds = [e.point.values for e in events if e.kind == "fold"]
    assert [f["depth"] for f in second["folds"]] == pytest.approx(
        [f["depth"] for f in folds], rel=1e-10)
    # other arguments than the interrupted run's: a clear error naming them
    assert main(["branch", "--from", "3.5", "--to", "9", "--out", str(out), "--resume"]) == 2
    assert "upper 8.0 -> 9.0" in capsys.readouterr().err


def test_collisional_branch_ends_on_its_asymptote(tmp_path, capsys) -> None:
    """Fig 6a: mdot* peaks and falls to 0 at a finite depth below Haff's dense limit (docs/model.md
    §9: "a little below 17.10"), as nu -> nu0; the hold-up grows monotonically along the branch.
    Peak (9.854 at h/d 11.40) and asymptote (16.296) are mesh converged: 2N cells agree to 1e-5."""
    def run(cells: int, out) -> dict:
        assert main(["branch", "--theory", "collisional", "--from", "1", "--to", "30",
                     "--cells", str(cells), "--out", str(out), "--json"]) == 0
        return json.loads(capsys.readouterr().out)

    out = tmp_path / "c.csv"
    summary = run(200, out)
    fine = run(400, tmp_path / "c400.csv")
    assert summary["completed"] is True and summary["folds"] == []
    assert "vertical asymptote" in summary["reason"]
    (peak,) = summary["mdot_extrema"]
    assert peak["kind"] == "max"
    (peak_fine,) = fine["mdot_extrema"]
    assert peak["mdot"] == pytest.approx(peak_fine["mdot"], rel=1e-5)
    assert peak["depth"] == pytest.approx(peak_fine["depth"], rel=1e-5)
    end = summary["asymptote"]
    assert end["depth"] == pytest.approx(fine["asymptote"]["depth"], rel=1e-5)
    limit = haff(make_parameters("smooth", "collisional", theta=15.0))["depth"]   # 17.0965
    assert 0.9 * limit < end["depth"] < limit
    rows = list(csv.DictReader(open(out)))
    holdup = [float(r["holdup"]) for r in rows]
    assert all(b > a for a, b in zip(holdup, holdup[1:]))
    assert float(rows[-1]["mdot"]) < 1e-2 * peak["mdot"]
    assert holdup[-1] < end["holdup"] < holdup[-1] * (1 + 1e-4)


def test_theta_branch_at_fixed_depth(tmp_path, capsys, table3) -> None:
    """theta from 15 to 16 deg at h/d = 9.89: starts on the Table 3 state and folds twice in
    theta (an S in mdot*-theta); folds are reported in theta, degrees."""
    out = tmp_path / "t.csv"
    assert main(["branch", "--parameter", "theta", "--depth", "9.89", "--from", "15",
                 "--to", "16", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader(open(out)))
    assert list(rows[0])[: len(COLUMNS) + 1] == ["theta", *COLUMNS]
    assert summary["parameter"] == "theta" and summary["points"] == len(rows)
    for key in COLUMNS:
        assert float(rows[0][key]) == pytest.approx(table3.values[key], rel=1e-8), key
    assert all(float(r["depth"]) == pytest.approx(9.89, rel=1e-9) for r in rows)
    theta = [float(r["theta"]) for r in rows]
    turns = [i for i in range(1, len(theta) - 1)
             if (theta[i] - theta[i - 1]) * (theta[i + 1] - theta[i]) < 0]
    assert len(turns) == len(summary["folds"]) == 2
    for fold, i in zip(summary["folds"], turns):         # each fold is beyond its CSV turn
        assert set(fold) == {"theta", "depth", "mdot", "holdup"}
        beyond = (fold["theta"] - theta[i]) * (1 if theta[i] > theta[i - 1] else -1)
        assert 0 <= beyond < 0.05 and 15.5 < fold["theta"] < 15.8


def test_parameter_branch_values_match_a_steady_solve() -> None:
    """A point of the theta branch reached by continuation (15 -> 15.5 deg at h/d = 3, a thin
    layer below the S-shaped range) is the steady state solved directly at 15.5 deg: every
    value, u* scaled with the new tan(theta)."""
    disc = Discretization(cells=100)
    chute = SteadyStates(make_parameters("smooth", "frictional-collisional", theta=15.0), disc)
    _, cont = chute.system("theta", "depth")
    prev = None
    for item in chute.branch(15.0, 16.0, parameter="theta", hold="depth", at=3.0):
        if isinstance(item, Point):
            if item.values["theta"] >= 15.5:
                reached = cont.solve_at(prev.X, math.radians(15.5)).values
                break
            prev = item
    direct = SteadyStates(make_parameters("smooth", "frictional-collisional", theta=15.5), disc)
    values = direct.solve("depth", 3.0).values
    for key in COLUMNS:
        assert reached[key] == pytest.approx(values[key], rel=1e-7), key
    assert reached["theta"] == pytest.approx(15.5, rel=1e-12)
