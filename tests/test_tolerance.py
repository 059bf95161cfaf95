"""Tolerance-driven solves (--tol, issue 12): the reported error estimate of mdot* bounds the
true error against a much finer solve, and a looser tolerance costs less.  Steady: the cells;
transient: the cells and the time stepper's rtol, for mdot*(t~) over the run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from granflow_fem.app import main as cli
from granflow_fem.app.options import EXIT_DONE, EXIT_INPUT
from granflow_fem.chute.refine import run_to_tolerance, series_difference, solve_to_tolerance
from granflow_fem.chute.transient import Transient
from granflow_fem.core.errors import ToleranceNotMet
from granflow_fem.discretize.model import ChuteModel, Discretization
from granflow_fem.core.parameters import make_parameters
from granflow_fem.solvers.timestep import StepPolicy

TABLE3_DEPTH = 9.89


@pytest.fixture(scope="module")
def reference():
    """mdot* of the Table 3 point to 1e-9 (its own estimate; the meshes below are coarser)."""
    chute, sol = solve_to_tolerance(make_parameters("smooth", None, "cgs"), "depth",
                                    TABLE3_DEPTH, 1e-9)
    assert sol.error_estimate <= 1e-9
    return chute.model.disc.cells, sol.values["mdot"]


@pytest.mark.parametrize("tol", [1e-3, 1e-5, 1e-7])
def test_error_estimate_bounds_the_true_error(reference, tol):
    ref_cells, ref = reference
    chute, sol = solve_to_tolerance(make_parameters("smooth", None, "cgs"), "depth",
                                    TABLE3_DEPTH, tol)
    true = abs(sol.values["mdot"] - ref) / ref
    assert sol.error_estimate <= tol
    assert true <= sol.error_estimate
    assert chute.model.disc.cells < ref_cells
    assert sol.values["depth"] == pytest.approx(TABLE3_DEPTH, rel=1e-10)


def test_holdup_target_and_bad_tolerance():
    params = make_parameters("smooth", None, "cgs")
    chute, sol = solve_to_tolerance(params, "H", 0.5, 1e-4)
    assert sol.values["holdup"] == pytest.approx(0.5, rel=1e-10) and sol.error_estimate <= 1e-4
    with pytest.raises(ValueError, match="tol"):
        solve_to_tolerance(params, "H", 0.5, 0.0)


# --- transient --tol -----------------------------------------------------------------------------
TABLE3_HOLDUP = 5.6107      # h/d = 9.89


def _from_rest(cells: int) -> Transient:
    flow = Transient(ChuteModel(make_parameters("smooth", None, "cgs"),
                                Discretization(cells=cells)))
    flow.rest(TABLE3_HOLDUP)
    return flow


@pytest.fixture(scope="module")
def transient_reference():
    """mdot*(t~) from rest to steady at the Table 3 hold-up on 200 cells at rtol 1e-8: its
    error, 1.5e-6 in time and 1e-7 in space relative to max mdot* (docs/performance.md), is a
    tenth of the smallest estimate below."""
    flow = _from_rest(200)
    times, mdot = [0.0], [flow.model.evaluate()["mdot"]]

    def record(rec):
        times.append(rec.t)
        mdot.append(flow.model.evaluate()["mdot"])

    res = flow.run(policy=StepPolicy(rtol=1e-8, atol=1e-8), on_step=record)
    assert res.steady
    return np.array(times), np.array(mdot)


@pytest.mark.verify       # three runs to steady; tol 1e-2: test_transient_tol_on_the_command_line
def test_transient_estimate_bounds_the_true_error(transient_reference):
    ref = transient_reference
    scale = np.max(np.abs(ref[1]))
    work = []
    for tol in (1e-2, 1e-3, 1e-4):
        acc = run_to_tolerance(_from_rest, tol)
        true = series_difference(acc.series, ref) / scale
        assert acc.estimate <= tol
        assert true <= acc.estimate, (tol, true, acc)
        assert acc.series[1][-1] == pytest.approx(ref[1][-1], rel=tol)   # the steady mdot*
        work.append(acc.cells * len(acc.series[0]))
    assert work[0] < work[1] < work[2]         # cells x steps of the run asked for


def test_transient_tol_beyond_the_time_stepper():
    """1e-8 over a whole transient needs an rtol below RTOL_MIN: refused before any run."""
    def start(cells):
        raise AssertionError("no run expected")

    with pytest.raises(ToleranceNotMet, match="beyond the time stepper"):
        run_to_tolerance(start, 1e-8)


@pytest.mark.parametrize("extra, words", [
    (["--tol", "1e-3", "--cells", "50"], "--cells contradicts it"),
    (["--tol", "1e-3", "--rtol", "1e-6"], "--rtol contradicts it"),
    (["--tol", "1e-3", "--perturb", "0.1"], "--perturb"),
    (["--tol", "1e-3", "--scheme", "ts-pseudo"], "not time-accurate"),
    (["--tol", "1"], "tol = 1 must be below 1"),
    (["--tol", "-1e-3"], "tol = -0.001 must be positive"),
])
def test_transient_tol_refuses_contradictions(extra, words, capsys):
    argv = ["transient", "--holdup", str(TABLE3_HOLDUP), "--until-steady", *extra]
    assert cli.main(argv) == EXIT_INPUT
    assert words in capsys.readouterr().err.strip().splitlines()[-1]


def test_transient_tol_on_the_command_line(transient_reference, capsys):
    """To a fixed t~ = 20 (the layer still accelerating): the JSON's mdot* is within its
    error_estimate of the reference at that time, and the estimate is the sum of its parts."""
    argv = ["transient", "--holdup", str(TABLE3_HOLDUP), "--t-final", "20", "--tol", "1e-2",
            "--json"]
    assert cli.main(argv) == EXIT_DONE
    out = json.loads(capsys.readouterr().out)
    ref_t, ref_mdot = transient_reference
    ref = CubicSpline(ref_t, ref_mdot)(20.0)
    assert out["t_final"] == pytest.approx(20.0, rel=1e-12)
    assert out["error_estimate"] == out["error_estimate_space"] + out["error_estimate_time"]
    scale = max(np.max(ref_mdot[ref_t <= 20.0]), ref)      # max mdot* of the run to t~ = 20
    assert abs(out["mdot"] - ref) / scale <= out["error_estimate"] <= 1e-2
    assert out["cells"] in (50, 100, 200) and 0 < out["rtol"] < 1e-2 and out["tol"] == 1e-2
