"""The Fig 7a branch (frictional-collisional, smooth plane, 15 deg) through both folds.

The paper (section 4, Fig 7a) gives the shape: mdot* rises to a maximum, falls to a minimum and
then rises monotonically, the curve folding back in h/d as well.  Fold locations have no printed
values, so they are checked by their definition (extrema of h/d along the branch) and by mesh
convergence (N and 2N cells must agree to 1e-5, issue 3).
"""

import csv
import json

import pytest

from granflow_fem.chute import Chute
from granflow_fem.cli import main
from granflow_fem.continuation import Event
from granflow_fem.model import Discretization
from granflow_fem.params import make_parameters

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


def _folds(cells: int) -> list[float]:
    chute = Chute(make_parameters("smooth", "frictional-collisional", theta=15.0),
                  Discretization(cells=cells))
    return [item.point.values["depth"] for item in chute.branch(1.0, 8.0)
            if isinstance(item, Event) and item.kind == "fold"]


def test_fold_locations_are_mesh_converged() -> None:
    coarse, fine = _folds(Discretization().cells), _folds(2 * Discretization().cells)
    assert len(coarse) == len(fine) == 2
    for a, b in zip(coarse, fine):
        assert abs(a - b) / b < 1e-5
