"""Linear stability of steady states, confirmed by the transient equations.

The rightmost eigenvalue sigma of the pencil J x = -sigma M x (SLEPc shift-invert) is checked
three ways:

* against dense QZ (scipy.linalg.eig) of the same matrices on a coarse mesh;
* against time stepping: a steady state is perturbed and the log-distance from it is fitted in
  the window 1/|sigma| < t < 3/|sigma| (steps below 0.05/|sigma|: implicit steps much longer
  than 1/sigma damp a growing mode); a stable state must decay back to itself, an unstable one
  must leave it and end on another steady state of the traced branch (found again by Newton
  from the branch, independently of the time stepping);
* against the branch geometry: a real eigenvalue crosses zero where the closed chute's hold-up
  H (fixed H) or the fed chute's mdot* (fixed feed) has an extremum along the branch, so the
  sign changes of sigma must sit at the extrema of those values of the branch points, and
  between them sign(sigma) = -sign(dH/ds) (closed) or -sign(dmdot/ds) (fed), s the arclength
  from the thin layer (stable).

Branches (smooth plane 15 deg collisional = Fig 6a and frictional-collisional = Fig 7a; rough
plane 19.5 deg frictional-collisional = Fig 10) are traced once per module on 60 P2 cells,
which keeps the growth rates within 0.5 % of 200 cells (Table 3: -0.0511 vs -0.0513; middle
state at h/d 5.5: +0.02553 at both).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import rel

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.solvers.continuation import Point
from granflow_fem.chute.transient import Transient
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters
from granflow_fem.solvers.stability import rightmost
from granflow_fem.solvers.timestep import StepPolicy

CELLS = 60
GROWTH_RTOL = 0.03       # measured growth vs sigma (measured: within 0.1 %)


@dataclass
class Traced:
    """A steady branch from h/d = 1 with the rightmost eigenvalues at every point."""

    chute: SteadyStates
    points: list[Point]
    closed: Transient
    fed: Transient
    sigma_closed: np.ndarray       # rightmost eigenvalue at each point
    sigma_fed: np.ndarray

    def values(self, key: str) -> np.ndarray:
        return np.array([p.values[key] for p in self.points])

    @property
    def arclength(self) -> np.ndarray:
        return np.array([p.arclength for p in self.points])

    def load(self, X: np.ndarray) -> None:
        """Put a state of the depth continuation into the model."""
        self.chute.system("depth")[0].set(X)

    def state(self, depth: float, segment: int = 0) -> np.ndarray:
        """The steady state at ``depth`` on the given monotone-in-depth segment of the branch
        (0: from the thin layer to the first fold, 1: to the second fold, ...), by Newton from
        the nearest branch point."""
        D = self.values("depth")
        turns = [i for i in range(1, len(D) - 1) if (D[i] - D[i - 1]) * (D[i + 1] - D[i]) < 0]
        bounds = [0] + turns + [len(D)]
        lo, hi = bounds[segment], bounds[segment + 1] + 1
        i = lo + int(np.argmin(np.abs(D[lo:hi] - depth)))
        _, cont = self.chute.system("depth")
        return cont.solve_at(self.points[i].X, depth).X

    def nearest_steady(self, depth: float, holdup: float) -> dict:
        """The branch's steady state nearest (depth, holdup), by Newton at that depth from the
        nearest branch point: independent of any time stepping."""
        D, H = self.values("depth"), self.values("holdup")
        i = int(np.argmin(np.hypot(D - depth, H - holdup)))
        _, cont = self.chute.system("depth")
        return cont.solve_at(self.points[i].X, depth).values


def _trace(plane: str, theory: str, theta: float, upper: float) -> Traced:
    chute = SteadyStates(make_parameters(plane, theory, theta=theta), Discretization(cells=CELLS))
    points = [p for p in chute.branch(1.0, upper) if isinstance(p, Point)]
    closed, fed = Transient(chute.model), Transient(chute.model, fed=True)
    sigma = {}
    for name, flow in (("closed", closed), ("fed", fed)):
        out = []
        for p in points:
            chute.system("depth")[0].set(p.X)
            out.append(flow.growth_rates(nev=2)[0])
        sigma[name] = np.array(out)
    return Traced(chute, points, closed, fed, sigma["closed"], sigma["fed"])


@pytest.fixture(scope="module")
def fig7a() -> Traced:
    """Smooth plane, 15 deg, frictional-collisional, h/d 1 to 12: both folds and extrema."""
    return _trace("smooth", "frictional-collisional", 15.0, 12.0)


@pytest.fixture(scope="module")
def fig6a() -> Traced:
    """Smooth plane, 15 deg, collisional: up to the dense-limit asymptote (h/d ~ 16.3)."""
    return _trace("smooth", "collisional", 15.0, 30.0)


@pytest.fixture(scope="module")
def fig10() -> Traced:
    """Rough plane, 19.5 deg, frictional-collisional, h/d 1 to 30, with the default step
    control (its curvature limit samples the narrow pair of hold-up turns at h/d 3.63/3.84)."""
    return _trace("rough", "frictional-collisional", 19.5, 30.0)


@pytest.fixture(scope="module")
def branches(fig7a, fig6a, fig10) -> dict[str, Traced]:
    return {"fig7a": fig7a, "fig6a": fig6a, "fig10": fig10}


# --- perturbation runs ------------------------------------------------------------------------
@dataclass
class Perturbed:
    sigma: complex            # SLEPc rightmost eigenvalue of the start state
    growth: float             # fitted d ln|X - X*| / dt
    start: dict               # observe() of the steady state
    end: dict                 # observe() at the end of the run
    steady: bool
    distance: float           # RMS |X - X*| of the finite-element unknowns at the end
    Xs: np.ndarray


def perturb(br: Traced, X: np.ndarray, fed: bool = False, noise: float = 1e-4,
            dH: float = 0.0, settle: bool = True, seed: int = 1) -> Perturbed:
    """Perturb the steady state X (random noise on the transformed unknowns, relative dH on the
    hold-up), integrate with BDF2 and fit the growth rate; then run on until steady."""
    flow = br.fed if fed else br.closed
    br.load(X)
    start = flow.observe()
    if fed:
        flow.set_feed(start["mdot"])
    sigma = flow.growth_rates(nev=3)[0]
    integ = flow.integrator
    n = integ.sys.n
    Xs = integ.sys.get().copy()
    m = flow.model
    m.w.x.array[:n] += noise * np.random.default_rng(seed).standard_normal(n)
    if dH:
        m.set_scalar("H", m.scalar("H") * (1.0 + dH))
    flow.reset()
    rate = abs(sigma.real)
    times, dist = [], []

    def record(rec) -> None:
        times.append(rec.t)
        dist.append(math.sqrt(np.mean((integ.sys.get()[:n] - Xs[:n]) ** 2)))

    res = flow.run("bdf2", t_final=3.3 / rate, until_steady=False, on_step=record,
                   policy=StepPolicy(dt=1e-2, dt_max=0.05 / rate, rtol=1e-6, atol=1e-6))
    assert res.reason == "t_final", res.reason
    t, d = np.array(times), np.array(dist)
    window = (t >= 1.0 / rate) & (t <= 3.0 / rate)
    assert window.sum() >= 20
    growth = float(np.polyfit(t[window], np.log(d[window]), 1)[0])
    steady = False
    if settle:
        res = flow.run("bdf2", until_steady=True, max_steps=2000)
        steady = res.steady
    distance = math.sqrt(np.mean((integ.sys.get()[:n] - Xs[:n]) ** 2))
    return Perturbed(sigma, growth, start, flow.observe(), steady, distance, Xs)



# --- SLEPc against dense QZ ---------------------------------------------------------------
@pytest.mark.parametrize("case", [("fig7a", 9.89, 2, False), ("fig7a", 5.5, 1, False),
                                  ("fig7a", 5.5, 1, True), ("fig10", 5.6, 0, False)],
                         ids=["table3-closed", "middle-closed", "middle-fed", "rough-closed"])
def test_slepc_matches_dense_eigenvalues(branches, case, dense_spectrum) -> None:
    """Every SLEPc eigenvalue is an eigenvalue of dense QZ on the same (J, M) to 1e-7, and no
    finite dense eigenvalue lies to the right of SLEPc's rightmost (M is singular: the algebraic
    rows give infinite eigenvalues, filtered by |sigma| < 1e6)."""
    name, depth, segment, fed = case
    br = branches[name]
    br.load(br.state(depth, segment))
    flow = br.fed if fed else br.closed
    if fed:
        flow.set_feed(flow.observe()["mdot"])
    J, M = flow.integrator.linearization()
    try:
        slepc = rightmost(J, M, nev=4)
        dense = dense_spectrum(J, M)
    finally:
        J.destroy()
        M.destroy()
    assert len(slepc) == 4
    for lam in slepc:
        assert np.min(np.abs(dense - lam)) < 1e-7 * max(1.0, abs(lam)), (lam, dense[:6])
    assert abs(dense[0] - slepc[0]) < 1e-7, (dense[:3], slepc[:3])
    # the flow's own entry point gives the same rightmost value
    assert abs(flow.growth_rates(nev=2)[0] - slepc[0]) < 1e-9


# --- closed chute: stable states decay back, unstable ones leave ---------------------------
@pytest.mark.parametrize("case", [("fig7a", 9.89, 2), ("fig6a", 14.0, 0), ("fig10", 2.5, 0),
                                  ("fig10", 20.0, 0)],
                         ids=["fig7a-table3", "fig6a-h14", "fig10-h2.5", "fig10-h20"])
def test_closed_stable_state_decays_at_sigma(branches, case) -> None:
    name, depth, segment = case
    br = branches[name]
    run = perturb(br, br.state(depth, segment))
    assert run.sigma.real < 0 and abs(run.sigma.imag) < 1e-9
    assert rel(run.growth, run.sigma.real) < GROWTH_RTOL, (run.growth, run.sigma)
    assert run.steady
    assert rel(run.end["mdot"], run.start["mdot"]) < 1e-6
    assert abs(run.end["depth"] - depth) < 1e-5 * depth
    assert run.distance < 1e-5
    assert run.end["mass_error"] < 1e-12


@pytest.mark.parametrize("case", [("fig7a", 5.5, 1), ("fig10", 5.6, 0)],
                         ids=["fig7a-middle-h5.5", "fig10-h5.6"])
def test_closed_unstable_state_grows_at_sigma_and_leaves(branches, case) -> None:
    """The perturbation grows at sigma and the run ends on another steady state with the same
    hold-up: a state of the traced branch (Newton from it gives the same mdot*) and stable."""
    name, depth, segment = case
    br = branches[name]
    run = perturb(br, br.state(depth, segment))
    assert run.sigma.real > 0 and abs(run.sigma.imag) < 1e-9
    assert rel(run.growth, run.sigma.real) < GROWTH_RTOL, (run.growth, run.sigma)
    assert run.steady
    end = run.end
    assert end["holdup"] == run.start["holdup"] and end["mass_error"] < 1e-12
    assert rel(end["mdot"], run.start["mdot"]) > 0.1 and run.distance > 0.1   # another state
    other = br.nearest_steady(end["depth"], end["holdup"])
    assert rel(other["holdup"], end["holdup"]) < 1e-6
    assert rel(other["mdot"], end["mdot"]) < 1e-6
    assert br.closed.growth_rates(nev=2)[0].real < 0             # the state it went to


# --- fed chute ------------------------------------------------------------------------------
def test_fed_stable_state_decays_at_sigma(fig7a) -> None:
    """Lower branch of Fig 7a (h/d 4.5, below the mdot* maximum): hold-up and profiles return."""
    run = perturb(fig7a, fig7a.state(4.5, 0), fed=True, dH=1e-4)
    assert run.sigma.real < 0 and abs(run.sigma.imag) < 1e-9
    assert rel(run.growth, run.sigma.real) < GROWTH_RTOL, (run.growth, run.sigma)
    assert run.steady
    assert rel(run.end["holdup"], run.start["holdup"]) < 1e-6
    assert rel(run.end["mdot"], run.start["mdot"]) < 1e-6
    assert run.distance < 1e-5


def test_fed_unstable_beyond_mdot_max_where_closed_is_stable(fig6a) -> None:
    """Fig 6a at h/d 14 (past the mdot* maximum): stable in a closed chute (decay tested above),
    unstable under flow-rate control.  A slightly smaller hold-up (mdot* > feed) drains; the run
    ends on the rising part of the branch with mdot* = feed, a stable fed state."""
    depth = 14.0
    peak = fig6a.values("depth")[int(np.argmax(fig6a.values("mdot")))]
    X = fig6a.state(depth)
    fig6a.load(X)
    assert fig6a.closed.growth_rates(nev=2)[0].real < 0
    run = perturb(fig6a, X, fed=True, noise=1e-5, dH=-1e-4)
    assert run.sigma.real > 0 and abs(run.sigma.imag) < 1e-9
    assert rel(run.growth, run.sigma.real) < GROWTH_RTOL, (run.growth, run.sigma)
    assert run.steady
    end = run.end
    assert rel(end["mdot"], run.start["mdot"]) < 1e-6          # mdot* = feed again
    assert end["depth"] < peak < depth                           # jumped below the maximum
    assert end["mass_error"] < 1e-12
    other = fig6a.nearest_steady(end["depth"], end["holdup"])
    assert rel(other["holdup"], end["holdup"]) < 1e-6
    assert rel(other["mdot"], end["mdot"]) < 1e-6
    assert fig6a.fed.growth_rates(nev=2)[0].real < 0


def test_fed_unstable_on_middle_branch_grows_at_sigma(fig7a) -> None:
    """Fig 7a middle branch (h/d 5.5): d mdot*/dH > 0 there, yet the fed chute is unstable (the
    branch lies between the mdot* extrema; the closed chute is unstable too).  Growth only: the
    jump to the upper branch costs ~10 s of Newton failures at the onset of friction."""
    run = perturb(fig7a, fig7a.state(5.5, 1), fed=True, dH=1e-4, settle=False)
    assert run.sigma.real > 0 and abs(run.sigma.imag) < 1e-9
    assert rel(run.growth, run.sigma.real) < GROWTH_RTOL, (run.growth, run.sigma)


# --- sign changes along the branches ----------------------------------------------------------
def _zero_crossings(s: np.ndarray, f: np.ndarray) -> list[float]:
    """Arclengths where f changes sign between points (linear interpolation)."""
    return [s[i] - f[i] * (s[i + 1] - s[i]) / (f[i + 1] - f[i])
            for i in range(len(f) - 1) if f[i] * f[i + 1] < 0]


def _extrema(s: np.ndarray, f: np.ndarray) -> list[tuple[float, float]]:
    """(arclength, value) of the interior extrema of f at the points, by a parabola through
    each extremal point and its two neighbours."""
    out = []
    for i in range(1, len(f) - 1):
        if (f[i] - f[i - 1]) * (f[i + 1] - f[i]) < 0:
            c = np.polyfit(s[i - 1:i + 2] - s[i], f[i - 1:i + 2], 2)
            ds = -c[1] / (2 * c[0])
            out.append((s[i] + ds, float(np.polyval(c, ds))))
    return out


def test_fig7a_sign_changes_at_holdup_and_mdot_extrema(fig7a) -> None:
    """Closed chute: sigma changes sign exactly twice, at the hold-up maximum and minimum of the
    branch points; fed chute: at the mdot* maximum and minimum (both pairs located from the
    points alone).  The two pairs are distinct places, so the test tells them apart."""
    s, H, mdot = fig7a.arclength, fig7a.values("holdup"), fig7a.values("mdot")
    spacing = np.diff(s)
    for sigma, f, other in ((fig7a.sigma_closed, H, mdot), (fig7a.sigma_fed, mdot, H)):
        zeros = _zero_crossings(s, sigma.real)
        ext = _extrema(s, f)
        ext_other = _extrema(s, other)
        assert len(zeros) == len(ext) == 2, (zeros, ext)
        for s0, (se, fe) in zip(zeros, ext):
            step = spacing[np.searchsorted(s, s0) - 1]
            assert abs(s0 - se) < 0.5 * step, (s0, se, step)       # measured <= 0.26 step
            assert rel(np.interp(s0, s, f), fe) < 5e-3            # measured <= 1.5e-3
            assert abs(s0 - se) < 0.25 * min(abs(s0 - so) for so, _ in ext_other)
    (_, H_max), (_, H_min) = _extrema(s, H)
    (_, m_max), (_, m_min) = _extrema(s, mdot)
    assert H_max > H_min and m_max > m_min


@pytest.mark.parametrize("name", ["fig7a", "fig6a", "fig10"])
def test_sign_of_sigma_follows_the_branch(branches, name) -> None:
    """Between the extrema (points whose both neighbours are monotone in the quantity):
    sign(sigma_closed) = -sign(dH/ds) and sign(sigma_fed) = -sign(dmdot/ds), the thin layer at
    the start of the branch being stable."""
    br = branches[name]
    checked = 0
    for sigma, f in ((br.sigma_closed, br.values("holdup")), (br.sigma_fed, br.values("mdot"))):
        for i in range(1, len(f) - 1):
            left, right = f[i] - f[i - 1], f[i + 1] - f[i]
            if left * right > 0 and abs(sigma[i].real) > 1e-4:
                assert np.sign(sigma[i].real) == -np.sign(left), (i, sigma[i], f[i - 1:i + 2])
                checked += 1
    assert checked > 0.6 * 2 * len(br.points)
    assert br.sigma_closed[0].real < 0 and br.sigma_fed[0].real < 0


def test_fig6a_closed_stable_everywhere_fed_unstable_past_the_maximum(fig6a) -> None:
    """Collisional Fig 6a: the hold-up rises monotonically, so no closed-chute state is unstable;
    the fed chute loses stability once, at the mdot* maximum."""
    H, s = fig6a.values("holdup"), fig6a.arclength
    assert np.all(np.diff(H) > 0)
    assert np.all(fig6a.sigma_closed.real < 0)
    zeros = _zero_crossings(s, fig6a.sigma_fed.real)
    (s_max, _), = _extrema(s, fig6a.values("mdot"))
    assert len(zeros) == 1
    assert abs(zeros[0] - s_max) < 0.5 * np.diff(s)[np.searchsorted(s, zeros[0]) - 1]
