"""The full normal momentum (docs/model.md §5b) against the quasi-static normal balance (5a).

Both have the same steady states (normal velocity v = 0, the normal balance integrated), so the
5b steady state found by Newton from the 5a one must converge to it under mesh refinement, and
the linear stability verdicts must agree; 5b adds normal (compaction) modes to the spectrum.
"""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def locked(table3, settled_flow):
    """The Table 3 state with normal inertia (5b), settled by Newton from the 5a profiles."""
    return settled_flow(table3, normal_inertia=True)


def test_same_steady_state_converging(table3, steady, locked, settled_flow) -> None:
    """mdot* of 5b approaches the 5a value (mesh converged to 2e-7) at second order."""
    coarse = settled_flow(steady("frictional-collisional", "depth", 9.89, cells=100),
                          normal_inertia=True)
    exact = table3.values["mdot"]
    err = [abs(f.model.evaluate()["mdot"] / exact - 1) for f in (coarse, locked)]
    assert err[1] < 1e-4
    assert np.log2(err[0] / err[1]) > 1.5, err
    assert locked.steady_residual() < 1e-9
    v = locked.model.profiles()["v"]
    assert np.max(np.abs(v)) < 1e-10                 # no normal motion in a steady state


def test_spectra_agree_and_5b_adds_compaction_waves(table3, locked, settled_flow) -> None:
    sigma_a = settled_flow(table3).growth_rates(nev=4)
    sigma_b = locked.growth_rates(nev=8)
    assert sigma_a[0].real < 0 and sigma_b[0].real < 0
    assert abs(sigma_b[0].real / sigma_a[0].real - 1) < 0.05
    assert np.any(np.abs(sigma_b.imag) > 1.0)        # oscillatory normal modes
    assert np.all(np.abs(sigma_a[:3].imag) < 1e-8)


def test_unstable_middle_state_in_both(steady, settled_flow) -> None:
    middle = steady("frictional-collisional", "depth", 5.5, near_mdot=3.5)
    sigma_a = settled_flow(middle).growth_rates(nev=4)
    sigma_b = settled_flow(middle, normal_inertia=True).growth_rates(nev=4)
    assert sigma_a[0].real > 0 and sigma_b[0].real > 0
    assert abs(sigma_b[0].real / sigma_a[0].real - 1) < 0.1
