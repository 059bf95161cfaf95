"""A tolerance-driven branch (`granflow branch --tol`): the reported error estimate bounds the
true error of what the branch reports (folds, mdot* extrema, mdot* at its first point) against a
much finer mesh, and a looser tolerance takes fewer cells (issue 12)."""

from __future__ import annotations

import csv
import json

import pytest

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.app.main import main
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

LOWER, UPPER = 3.5, 8.0          # the S of Fig 7a: both folds and both mdot* extrema
REFERENCE_CELLS = 800


@pytest.fixture(scope="module")
def reference() -> dict:
    """Folds, extrema and the first point of the branch on 800 cells (error about 1e-9)."""
    items = list(SteadyStates(make_parameters(), Discretization(cells=REFERENCE_CELLS))
                 .branch(LOWER, UPPER))
    events = [i for i in items if hasattr(i, "kind")]
    first = next(i for i in items if not hasattr(i, "kind"))
    return {"fold_depth": sorted(e.point.values["depth"] for e in events if e.kind == "fold"),
            "fold_mdot": sorted(e.point.values["mdot"] for e in events if e.kind == "fold"),
            "extremum_mdot": sorted(e.point.values["mdot"] for e in events
                                    if e.kind in ("max", "min")),
            "first_mdot": first.values["mdot"]}


def _run(tmp_path, capsys, tol: float) -> tuple[dict, list[dict]]:
    out = tmp_path / f"b{tol:g}.csv"
    assert main(["branch", "--from", str(LOWER), "--to", str(UPPER), "--tol", str(tol),
                 "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    with open(out) as f:
        return summary, list(csv.DictReader(f))


def _relative(a: list[float], b: list[float]) -> float:
    assert len(a) == len(b) == 2
    return max(abs(x - y) / abs(y) for x, y in zip(a, b))


def test_error_estimate_bounds_the_true_error(reference, tmp_path, capsys) -> None:
    cells = {}
    for tol in (1e-3, 1e-4, 1e-5):
        summary, rows = _run(tmp_path, capsys, tol)
        assert summary["completed"] and summary["tol"] == tol
        assert summary["error_estimate"] <= tol
        true = max(
            _relative(sorted(f["depth"] for f in summary["folds"]), reference["fold_depth"]),
            _relative(sorted(f["mdot"] for f in summary["folds"]), reference["fold_mdot"]),
            _relative(sorted(e["mdot"] for e in summary["mdot_extrema"]),
                      reference["extremum_mdot"]),
            abs(float(rows[0]["mdot"]) - reference["first_mdot"]) / reference["first_mdot"])
        assert true <= summary["error_estimate"]
        assert summary["points"] == len(rows)
        cells[tol] = summary["cells"]
    assert cells[1e-3] < cells[1e-5] < REFERENCE_CELLS


def test_bad_tolerance_is_refused(capsys) -> None:
    for bad in ("0", "1.5", "nan"):
        assert main(["branch", "--tol", bad, "--out", "/tmp/never.csv"]) == 2
        assert "tol" in capsys.readouterr().err
