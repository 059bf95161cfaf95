"""The two Coulomb friction laws (docs/model.md §3; issue 9).

Checked against exact numbers and limits of sequences:
- the smooth max has no cancellation (against 50-digit decimal arithmetic) and the Coulomb
  excess tends to sgn(S) max(|S| - Y, 0) within delta/2;
- on the Table 3 state, the inverse law converges at second order in eps and the regularized
  law at first order, to the same eps -> 0 limit;
- with the defaults, Table 3's mdot*, u_L*, u_sl*, T0* are within 1e-6 of the exact model
  (eps -> 0, mesh -> 0 by Richardson extrapolation over 200/400/800 cells), and halving eps
  moves them by less than 2e-7;
- the steady shear stress is the exact linear S = B (W + H (1 - xi)) and the locked block
  shears at less than 1e-6 of the rate at the plane;
- the growth rates of both laws agree within 1 % along the Fig 7a branch, closed and fed.
"""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
from conftest import rel

from granflow_fem.physics import closures as cl
from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON as paper
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.solvers.continuation import Point
from granflow_fem.chute.transient import Transient
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import DEFAULT_EPS, make_parameters

DEPTH = 9.89                                  # Table 3
KEYS = ("mdot", "u_surface", "u_slip", "T_base")



# --- the smooth max and the Coulomb excess ---------------------------------------------------
def test_smooth_max_has_no_cancellation():
    getcontext().prec = 50
    delta = 1e-6
    x = np.array([-1e3, -1.0, -1e-3, -1e-6, 0.0, 1e-6, 1e-3, 1.0, 1e3])
    exact = [float((Decimal(v) + (Decimal(v) ** 2 + Decimal(delta) ** 2).sqrt()) / 2) for v in x]
    assert np.allclose(cl.smooth_max(x, delta), exact, rtol=1e-14, atol=0)
    naive = 0.5 * (x + np.sqrt(x**2 + delta**2))
    assert naive[0] == 0.0 and cl.smooth_max(x, delta)[0] > 0    # what the cancellation loses


def test_coulomb_excess_is_odd_and_tends_to_the_exact_law():
    S = np.linspace(-3.0, 3.0, 601)
    Y, delta = 1.2, 1e-3
    excess = cl.coulomb_excess(S, Y, delta)
    assert np.allclose(excess, -cl.coulomb_excess(-S, Y, delta), rtol=0, atol=1e-15)
    exact = np.sign(S) * np.maximum(np.abs(S) - Y, 0.0)
    assert np.max(np.abs(excess - exact)) <= delta / 2 * (1 + 1e-12)
    assert np.all(np.diff(excess) > 0)                           # strictly increasing in S
    assert np.allclose(cl.coulomb_excess(S, 0.0, delta), S, rtol=1e-15, atol=1e-15)  # no friction


# --- order in eps ------------------------------------------------------------------------------
def table3_by_eps(friction: str, eps_list, cells: int) -> list[dict]:
    """Table 3 quantities at each eps, by Newton at the fixed depth from the previous eps."""
    chute = SteadyStates(make_parameters(friction=friction, eps=eps_list[0]),
                         Discretization(cells=cells))
    chute.solve("depth", DEPTH)
    system, continuation = chute.system("depth")
    out = []
    for eps in eps_list:
        chute.model.set_scalar("eps", eps)
        continuation.solve_at(system.get(), DEPTH)
        v = chute.model.evaluate()
        out.append({k: float(v[k]) for k in KEYS})
    return out


def test_eps_orders_and_common_limit():
    """Inverse law: order 2 in eps; regularized: order 1; both extrapolate to the inverse
    law's eps -> 0 value on the default mesh (on coarse meshes the regularized law's transition
    layer, of width ~eps in shear rate, is not resolved and its discrete limit differs)."""
    eps = (1e-4, 5e-5, 2.5e-5)
    cells = Discretization().cells
    inverse = table3_by_eps("inverse", eps + (1e-8,), cells)
    regular = table3_by_eps("regularized", eps, cells)
    limit = inverse[-1]
    for k in ("mdot", "u_surface"):
        a, b, c = (r[k] for r in inverse[:3])
        assert math.log2((a - b) / (b - c)) == pytest.approx(2.0, abs=0.1), k
        assert rel(c + (c - b) / 3, limit[k]) < 1e-9, k          # second-order Richardson
        a, b, c = (r[k] for r in regular)
        assert math.log2((a - b) / (b - c)) == pytest.approx(1.0, abs=0.1), k
        assert rel(2 * c - b, limit[k]) < 2e-6, k                # first-order Richardson


# --- the defaults against the exact model ------------------------------------------------------
def test_table3_defaults_within_1e6_of_the_exact_model():
    """mesh -> 0 by Richardson over 200/400/800 cells (order observed, about 3), eps -> 0 by the
    inverse law's O(eps^2) (6e-10 at the default eps, below the Newton tolerance)."""
    cells = Discretization().cells
    results = {n: table3_by_eps("inverse", (DEFAULT_EPS["inverse"],), n)[0]
               for n in (cells, 2 * cells, 4 * cells)}
    halved = table3_by_eps("inverse", (DEFAULT_EPS["inverse"], DEFAULT_EPS["inverse"] / 2),
                           cells)
    for k in KEYS:
        a, b, c = (results[n][k] for n in sorted(results))
        order = math.log2(abs(a - b) / abs(b - c))
        assert 2.5 < order < 3.5, (k, order)
        exact = c + (c - b) / (2**order - 1)
        assert rel(a, exact) < 1e-6, (k, a, exact)
        assert rel(halved[1][k], halved[0][k]) < 2e-7, k


# --- the locked block -------------------------------------------------------------------------
def test_exact_shear_stress_and_locked_block(table3):
    prof, p = table3.profiles, table3.params
    H, B = table3.values["holdup"], p.B
    W = paper.surface_load(prof["nu"][-1], p.nu0, p.k_surface)
    S = B * (W + H * (1.0 - prof["xi"]))                          # steady momentum (2), exact
    assert np.max(np.abs(prof["shear_stress"] - S)) < 1e-12 * S.max()
    Y = prof["normal_stress_frictional"] * math.sin(math.radians(p.phi))
    shear = np.abs(np.gradient(prof["u"], prof["y"]))
    locked = np.flatnonzero(Y > S)
    assert locked.size > 0.5 * len(S) and np.all(np.diff(locked) == 1)   # one block on top
    block = locked[3:]                              # nodes next to the yield point excluded
    assert shear[block].max() < 1e-6 * shear[0]


# --- stability ------------------------------------------------------------------------------
# (h/d, direction of the branch there): first arc, middle arc (unstable with H fixed), third arc
TARGETS = ((3.0, 1), (5.5, -1), (5.0, 1), (9.89, 1), (20.0, 1))


def growth_rates_on_fig7a(friction: str) -> list[tuple[float, float]]:
    """(closed, fed) growth rates at the TARGETS met in order along the Fig 7a branch."""
    chute = SteadyStates(make_parameters(friction=friction))
    system, continuation = chute.system("depth")
    closed, fed = Transient(chute.model), Transient(chute.model, fed=True)
    fed.set_feed(0.0, relax=10.0)
    crossings, prev, wanted = [], None, list(TARGETS)
    for item in chute.branch(1.0, 25.0):
        if not isinstance(item, Point):
            continue
        if prev is not None and wanted:
            depth, direction = wanted[0]
            if (prev.X[-1] - depth) * (item.X[-1] - depth) <= 0 \
                    and (item.X[-1] - prev.X[-1]) * direction > 0:
                crossings.append(prev.X.copy())
                wanted.pop(0)
        prev = item
    assert not wanted, wanted
    rates = []
    for X, (depth, _) in zip(crossings, TARGETS):
        continuation.solve_at(X, depth)
        rates.append((closed.growth_rates(nev=4)[0].real, fed.growth_rates(nev=4)[0].real))
    return rates


def test_growth_rates_of_the_two_laws_agree_along_fig7a():
    inverse = growth_rates_on_fig7a("inverse")
    regular = growth_rates_on_fig7a("regularized")
    for (depth, _), a, b in zip(TARGETS, inverse, regular):
        for chute, x, y in zip(("closed", "fed"), a, b):
            assert rel(x, y) < 0.01, (depth, chute, x, y)
    assert inverse[1][0] > 0 > inverse[0][0]      # the middle arc is unstable with H fixed
