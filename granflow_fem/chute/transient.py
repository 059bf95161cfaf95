"""Time-dependent chute flow and the linear stability of its steady states.

A closed chute keeps its hold-up H (docs/model.md §5a: H fixed, the surface volume fraction nu_s is
the algebraic unknown of the surface condition).  A fed chute (docs/model.md §5c) has H an unknown
with the lumped balance

    dH/dt~ = (mdot_feed - mdot*) / L~,

where L~ (``relax``) is a relaxation length in particle diameters.  Both integrate the one
residual ``ChuteModel.F`` with :class:`granflow_fem.timestep.Integrator`, and the stability of a
steady state is the rightmost eigenvalue of the same residual's pencil (J, M).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dolfinx import fem

from ..core.errors import ToleranceNotMet
from ..core.files import atomic_savez
from ..discretize.model import TOL_CELLS, ChuteModel
from ..physics import closures as cl
from ..solvers.stability import rightmost
from ..solvers.timestep import Integrator, Record, RunResult, StepPolicy

T_REST = 1e-3        # T* of the "rest" initial state (a still, barely agitated layer)
RUNAWAY_DEPTH = 1e4  # h/d beyond which a run is reported as running away
BALANCE_TOL = 1e-6   # a start whose normal balance is off by more is made consistent
# run_to_tolerance: the share of the tolerance given to the time error; the measured law
# max_t |mdot* error| / max mdot* ~ 0.4 rtol^(2/3) (BDF2 from rest at the Table 3 hold-up, rtol
# 1e-2 ... 1e-8; docs/performance.md), which only picks the first rtol (the estimate of each
# run decides); the time companion's rtol factor and the least order q of the time error in
# rtol that its estimate assumes (measured: 0.4 over 20-35 steps, 2/3 asymptotically)
TIME_SHARE = 0.25
RTOL_LAW = (0.4, 2.0 / 3.0)
LOOSER = 8.0
TIME_ORDER_MIN = 1.0 / 3.0
RTOL_MIN = 1e-12     # tighter local error tolerances meet the Newton solves' round-off


class ChuteFlow:
    """Transient flow of one ChuteModel, closed (fixed H) or fed (H obeys 5c).

    Args:
        model: the chute model (its state w, scalars and residual F are used in place).
        fed: flow-rate control of docs/model.md §5c instead of a fixed hold-up.
        feed: mdot_feed as a function of t~ (fed chute; default: constant, set by ``set_feed``).
        relax: the relaxation length L~ of the fed chute (this flow's own; see ``set_feed``).
    """

    def __init__(self, model: ChuteModel, fed: bool = False,
                 feed: Callable[[float], float] | None = None, relax: float = 10.0) -> None:
        self.model, self.fed, self.feed = model, fed, feed
        S, G = model.scalars, model.constraints
        scalars = [S[name] for name, _ in model.closure]
        constraints = [G[name] for _, name in model.closure]
        # the fed chute's own scalars: mdot_feed, L~ and the rate of H
        self._feed, self._relax, H_dot = (fem.Function(model.R) for _ in range(3))
        self.set_feed(0.0, relax)
        rates = {}
        if fed:               # 5c: dH/dt~ = (mdot_feed - mdot*) / L~
            scalars.append(S["H"])
            constraints.append((H_dot - (self._feed - model.mdot_density) / self._relax)
                               * model.dx)
            rates[S["H"]] = H_dot
        at_time = (lambda t: self._feed.x.array.fill(feed(t))) if feed else None
        self.integrator = Integrator(model.F, model.w, model.w_dot, scalars, constraints, rates,
                                     at_time=at_time, pivoting=model.pivoting,
                                     prefix=("granflow_fed_" if fed else "granflow_closed_")
                                     + ("5b_" if model.normal_inertia else "")
                                     + model.fixed["friction"][:3] + "_")

    # --- initial states -------------------------------------------------------------------
    def reset(self, t: float = 0.0) -> None:
        """Start a new run at time t from the current state (forgets the step history).

        The quasi-static normal balance (5a) is algebraic: a state that violates it (a changed
        hold-up, a user profile) is first made consistent by ``balance``, else a small first
        step would have to jump the volume fraction and Newton would stall."""
        if not self.model.normal_inertia and self.normal_balance_error() > BALANCE_TOL:
            self.balance()
        self.integrator.initialize(t)

    def normal_balance_error(self) -> float:
        """Max-norm of the normal-balance rows and the surface condition at the current state."""
        R = self.integrator.steady_residual_vector()    # these rows have no rates
        return float(max(np.max(np.abs(R[self.model.dofs["z"]])), abs(R[self.integrator.sys.n])))

    def balance(self) -> None:
        """Make the state consistent with the normal balance (5a) at its T* and H: nu at every
        node from ``ChuteModel.normal_balance``."""
        m = self.model
        nu, nu_s = m.normal_balance(np.exp(m.w.x.array[m.dofs["s"]]), m.xi)
        m.set_scalar("nu_s", nu_s)
        m.w.x.array[m.dofs["z"]] = np.log(nu / (m.nu0 - nu))

    def rest(self, H: float, T: float = T_REST) -> None:
        """A layer at rest: u~ = 0, uniform T* = T (default T_REST), nu from the normal balance
        with that T* (a consistent start: the normal balance is algebraic)."""
        m = self.model
        m.set_scalar("H", H)
        xi = np.linspace(0.0, 1.0, 2001)
        nu, nu_s = m.normal_balance(np.full_like(xi, T), xi)
        m.set_scalar("nu_s", nu_s)
        m.set_scalar("reaction", H + cl.surface_load(nu_s, m.nu0, m.fixed["k"]))   # 5b: base
        m.set_state(lambda x: np.interp(x, xi, nu), lambda x: 0 * x, lambda x: 0 * x + T)
        self.reset()

    def set_feed(self, mdot_feed: float, relax: float | None = None) -> None:
        """Constant feed rate (fed chute) and optionally the relaxation length L~."""
        self._feed.x.array[:] = mdot_feed
        if relax is not None:
            if not relax > 0:
                raise ValueError(f"relax = {relax} must be positive")
            self._relax.x.array[:] = relax

    @property
    def feed_rate(self) -> float:
        """mdot_feed of the fed chute now."""
        return float(self._feed.x.array[0])

    @property
    def relax(self) -> float:
        """The relaxation length L~ of the fed chute."""
        return float(self._relax.x.array[0])

    # --- running --------------------------------------------------------------------------
    def observe(self) -> dict:
        """depth, holdup, mdot and the energies of the current state, and the mass drift."""
        m = self.model
        v = m.evaluate()
        b = m.budget()
        H = m.scalar("H")
        return dict(depth=v["depth"], holdup=v["holdup"], mdot=v["mdot"], T_base=v["T_base"],
                    u_surface=v["u_surface"], kinetic=b["kinetic"], thermal=b["thermal"],
                    mass_error=abs(b["mass"] - H) / H)

    def run(self, scheme: str = "bdf2", t_final: float = math.inf, until_steady: bool = True,
            steady_tol: float = 1e-9, policy: StepPolicy | None = None,
            on_step: Callable[[Record], None] | None = None, max_steps: int = 100000
            ) -> RunResult:
        """Integrate from the current state (see Integrator.run); a layer that deepens beyond
        RUNAWAY_DEPTH or whose velocity grows without bound ends the run as "runaway"."""
        integ = self.integrator
        if not integ.history:
            self.reset()

        def stop() -> str | None:
            v = self.model.evaluate()
            if not (math.isfinite(v["mdot"]) and math.isfinite(v["T_base"])) \
                    or v["depth"] > RUNAWAY_DEPTH:
                return f"runaway: depth {v['depth']:.4g}, mdot* {v['mdot']:.4g} at t~ = {integ.t:.6g}"
            return None

        return integ.run(scheme, t_final, until_steady, steady_tol, policy, max_steps,
                         on_step, stop)

    def settle(self) -> int:
        """Newton on the steady problem (rates zero) from the current state, at the current H
        (closed) or feed (fed); returns the iterations and starts a new run there."""
        self.integrator.set_rates(0.0, np.zeros(self.integrator.sys.m))
        its = self.integrator.sys.solve()
        self.reset(self.integrator.t)
        return its

    def steady_residual(self) -> float:
        """Max-norm of the steady residual at the current state (as the steady solver sees)."""
        return self.integrator.steady_residual()

    # --- stability ------------------------------------------------------------------------
    def growth_rates(self, nev: int = 6, target: float = 0.05) -> np.ndarray:
        """Rightmost eigenvalues of the current (steady) state; for a fed chute the feed is
        set to the state's own mdot*, so that the state is steady under flow-rate control."""
        if self.fed:
            self.set_feed(self.model.evaluate()["mdot"])
        J, M = self.integrator.linearization()
        try:
            return rightmost(J, M, nev=nev, target=target)
        finally:
            J.destroy()
            M.destroy()

    # --- checkpoints ----------------------------------------------------------------------
    def save(self, path: Path | str) -> None:
        """Write the run's history (enough to continue exactly) to an .npz file."""
        m = self.model
        atomic_savez(path, **self.integrator.checkpoint(), fed=self.fed, H=m.scalar("H"),
                     feed=self.feed_rate, relax=self.relax, cells=m.disc.cells,
                     degree=m.disc.degree)

    def load(self, path: Path | str) -> None:
        """Continue from a checkpoint written by ``save`` (same discretization)."""
        data = np.load(path)
        if (int(data["cells"]), int(data["degree"])) != (self.model.disc.cells,
                                                          self.model.disc.degree):
            raise ValueError(f"{path}: checkpoint of {int(data['cells'])} P{int(data['degree'])} "
                             f"cells, this run has {self.model.disc.cells} "
                             f"P{self.model.disc.degree}")
        if bool(data["fed"]) != self.fed:
            raise ValueError(f"{path}: checkpoint of a {'fed' if data['fed'] else 'closed'} chute")
        self.model.set_scalar("H", float(data["H"]))
        self.set_feed(float(data["feed"]), float(data["relax"]))
        self.integrator.restore(data["times"], data["states"], float(data["dt_next"]))


def branch_stability(flow: ChuteFlow, set_state: Callable[[np.ndarray], None],
                     states: list[np.ndarray], nev: int = 4) -> list[np.ndarray]:
    """Rightmost eigenvalues at each state of a branch: ``set_state(X)`` loads a branch point
    (e.g. a continuation system's ``set``) into ``flow.model``."""
    out = []
    for X in states:
        set_state(X)
        out.append(flow.growth_rates(nev=nev))
    return out


def growth_rate(flow: ChuteFlow, set_state: Callable[[np.ndarray], None], X: np.ndarray) -> float:
    """The growth rate (rightmost Re sigma) of the branch point X, loaded by ``set_state``."""
    return float(branch_stability(flow, set_state, [X], nev=3)[0][0].real)


@dataclass
class Accuracy:
    """The discretization a tolerance-driven run chose and its error estimates of mdot*(t~):
    max over the run of the error, relative to max |mdot*|."""

    cells: int
    rtol: float
    space: float
    time: float
    runs: int                 # transient runs it took
    series: tuple[np.ndarray, np.ndarray]    # (t~, mdot*) of the run at cells and rtol

    @property
    def estimate(self) -> float:
        return self.space + self.time


def series_difference(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
                       ) -> float:
    """max |mdot*_a - mdot*_b| over the step times of both runs (t~, mdot*), each run's series
    a cubic spline through its steps and, after its last step (steady), its last value."""
    from scipy.interpolate import CubicSpline     # a transient without --tol needs no scipy

    t = np.union1d(a[0], b[0])
    at = [CubicSpline(*s)(np.minimum(t, s[0][-1])) if len(s[0]) > 1 else np.full_like(t, s[1][0])
          for s in (a, b)]
    return float(np.max(np.abs(at[0] - at[1])))


def run_to_tolerance(start: Callable[[int], ChuteFlow], tol: float, scheme: str = "bdf2",
                     t_final: float = math.inf, until_steady: bool = True,
                     steady_tol: float = 1e-9, policy: StepPolicy | None = None,
                     max_steps: int = 100000) -> Accuracy:
    """The cells and local error tolerance rtol for which mdot*(t~) of the run (``ChuteFlow.run``
    with these arguments) is accurate to ``tol`` relative to max |mdot*| over the run.

    ``start(cells)`` is the flow on that many cells in its initial state.  The time error is
    estimated against the same mesh at LOOSER times the rtol: with a global error ~ rtol^q,
    q >= TIME_ORDER_MIN (per-step error control of an order-p scheme gives p/(p + 1) once
    asymptotic), ``time`` = difference / (LOOSER^q_min - 1) bounds it.  rtol is first set so
    that this estimate is TIME_SHARE of tol by the law RTOL_LAW; the mesh is doubled from
    TOL_CELLS[0] cells at that rtol until two successive meshes agree to the rest of tol (the
    estimate ``space`` is their difference, as in ``chute.solve_to_tolerance``: it bounds the
    finer error when the mesh sequence converges monotonically at any order >= 1; it also holds
    the difference of the two runs' time errors); then rtol is divided by LOOSER until
    space + time <= tol.
    """
    if not (math.isfinite(tol) and 0 < tol < 1):
        raise ValueError(f"tol = {tol} must be in (0, 1)")
    base = policy or StepPolicy()
    coeff, order = RTOL_LAW
    gain = LOOSER ** TIME_ORDER_MIN - 1.0    # error(LOOSER rtol) - error(rtol) >= gain error(rtol)
    rtol = (TIME_SHARE * tol * gain / (coeff * (LOOSER ** order - 1.0))) ** (1.0 / order)
    if rtol < RTOL_MIN:
        raise ToleranceNotMet(f"tol = {tol:g} is beyond the time stepper: it needs rtol "
                              f"{rtol:.2g}, below {RTOL_MIN:g}")
    runs = 0

    def series(cells: int, rtol: float) -> tuple[np.ndarray, np.ndarray]:
        nonlocal runs
        runs += 1
        flow = start(cells)
        times, mdot = [flow.integrator.t], [flow.model.evaluate()["mdot"]]

        def record(rec: Record) -> None:
            times.append(rec.t)
            mdot.append(flow.model.evaluate()["mdot"])

        res = flow.run(scheme, t_final, until_steady, steady_tol,
                       dataclasses.replace(base, rtol=rtol, atol=rtol), record, max_steps)
        if not (res.steady if until_steady else res.reason == "t_final"):
            raise ToleranceNotMet(f"tol = {tol:g}: the run on {cells} cells at rtol {rtol:.3g} "
                                  f"stopped at t~ = {res.t_final:.6g}: {res.reason}")
        return np.array(times), np.array(mdot)

    def difference(a, b) -> float:
        return series_difference(a, b) / float(np.max(np.abs(b[1])))

    cells = TOL_CELLS[0]
    coarse = series(cells, rtol)
    while True:
        cells *= 2
        if cells > TOL_CELLS[1]:
            raise ToleranceNotMet(f"tol = {tol:g} not met with {cells // 2} cells (space "
                                  f"estimate {space:.3g})")
        fine = series(cells, rtol)
        space = difference(coarse, fine)
        if space <= (1.0 - TIME_SHARE) * tol:
            break
        coarse = fine
    loose = series(cells, LOOSER * rtol)
    while True:
        time = difference(loose, fine) / gain
        if space + time <= tol:
            return Accuracy(cells, rtol, space, time, runs, fine)
        if rtol / LOOSER < RTOL_MIN:
            raise ToleranceNotMet(f"tol = {tol:g} not met at rtol {rtol:.3g} (time estimate "
                                  f"{time:.3g}; space {space:.3g})")
        rtol /= LOOSER
        loose, fine = fine, series(cells, rtol)
