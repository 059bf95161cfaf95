"""The full normal momentum (MODEL.md 5b) against the quasi-static normal balance (5a).

Both have the same steady states (normal velocity v = 0, the normal balance integrated), so the
5b steady state found by Newton from the 5a one must converge to it under mesh refinement, and
the linear stability verdicts must agree; 5b adds normal (compaction) modes to the spectrum.
"""

from __future__ import annotations

import numpy as np
import pytest

from granflow_fem import closures as cl
from granflow_fem.dynamics import ChuteFlow
from granflow_fem.model import ChuteModel, Discretization


def normal_inertia_state(state, cells: int) -> ChuteFlow:
    """A 5b model at the 5a steady state ``state`` (a conftest Steady), settled by Newton."""
    p = state.params
    m = ChuteModel(p, Discretization(cells=cells), normal_inertia=True)
    H, nu_s = state.values["holdup"], state.values["nu_surface"]
    m.set_scalar("H", H)
    m.set_scalar("nu_s", nu_s)
    m.set_scalar("reaction", H + cl.surface_load(nu_s, p.nu0, p.k_surface))
    prof = state.profiles
    m.set_state(*(lambda x, k=k: np.interp(x, prof["xi"], prof[k]) for k in ("nu", "u", "T")))
    flow = ChuteFlow(m)
    flow.settle()
    return flow


@pytest.fixture(scope="module")
def locked(table3):
    return normal_inertia_state(table3, 200)


def test_same_steady_state_converging(table3, steady, locked) -> None:
    """mdot* of 5b approaches the 5a value (mesh converged to 2e-7) at second order."""
    coarse = normal_inertia_state(steady("frictional-collisional", "depth", 9.89, cells=100), 100)
    exact = table3.values["mdot"]
    err = [abs(f.model.evaluate()["mdot"] / exact - 1) for f in (coarse, locked)]
    assert err[1] < 1e-4
    assert np.log2(err[0] / err[1]) > 1.5, err
    assert locked.steady_residual() < 1e-9
    v = locked.model.profiles()["v"]
    assert np.max(np.abs(v)) < 1e-10                 # no normal motion in a steady state


def test_spectra_agree_and_5b_adds_compaction_waves(table3, locked) -> None:
    sigma_a = _growth_5a(table3)
    sigma_b = locked.growth_rates(nev=8)
    assert sigma_a[0].real < 0 and sigma_b[0].real < 0
    assert abs(sigma_b[0].real / sigma_a[0].real - 1) < 0.05
    assert np.any(np.abs(sigma_b.imag) > 1.0)        # oscillatory normal modes
    assert np.all(np.abs(sigma_a[:3].imag) < 1e-8)


def test_unstable_middle_state_in_both(steady) -> None:
    middle = steady("frictional-collisional", "depth", 5.5, near_mdot=3.5)
    sigma_a = _growth_5a(middle)
    sigma_b = normal_inertia_state(middle, 200).growth_rates(nev=4)
    assert sigma_a[0].real > 0 and sigma_b[0].real > 0
    assert abs(sigma_b[0].real / sigma_a[0].real - 1) < 0.1


def _growth_5a(state) -> np.ndarray:
    """Rightmost eigenvalues of the 5a model at a steady state (loaded from its profiles)."""
    m = ChuteModel(state.params, state.disc)
    m.set_scalar("H", state.values["holdup"])
    m.set_scalar("nu_s", state.values["nu_surface"])
    prof = state.profiles
    m.set_state(*(lambda x, k=k: np.interp(x, prof["xi"], prof[k]) for k in ("nu", "u", "T")))
    flow = ChuteFlow(m)
    flow.settle()
    return flow.growth_rates(nev=4)
