"""A tolerance-driven steady solve (--tol): the reported error estimate of mdot* bounds the
true error against a much finer solve, and a looser tolerance takes fewer cells (issue 12)."""

from __future__ import annotations

import pytest

from granflow_fem.chute import solve_to_tolerance
from granflow_fem.params import make_parameters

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
