"""Meshes chosen for an accuracy: the one refinement loop of every tolerance-driven run
(:func:`refine`) and what it refines: a steady state (:func:`solve_to_tolerance`), the mdot*(t~)
of a transient run (:func:`run_to_tolerance`) and, through the mesh check of a branch
(:func:`branch_change`, :class:`BranchMarks`), a branch run (:func:`.branch.run_branch`).

A run to a tolerance starts on TOL_CELLS[0] cells and refines the mesh (twice the cells, or as
its caller chooses) until the estimate of the error of its result meets the tolerance, or the
next mesh would have more than TOL_CELLS[1] cells.  The estimates compare two meshes: with
an error that falls monotonically as N^-p, p >= 1, the difference between N and 2N cells bounds
the error on 2N cells (that error is the difference / (2^p - 1)), and twice the difference
bounds the error on N cells.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from ..core.errors import ConvergenceError, NoSteadyState, ToleranceNotMet
from ..core.parameters import CONTINUATION, Parameters
from ..discretize.model import TOL_CELLS, Discretization, graded_points
from ..physics.closures import LUN_JOHNSON_JACKSON, ClosureSet
from ..solvers.continuation import Event, Point
from ..solvers.timestep import Record, StepPolicy
from .steady import SteadyStates, Solution
from .transient import Transient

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

R = TypeVar("R")


@dataclass
class Refined(Generic[R]):
    """The last mesh of a refinement loop (:func:`refine`) and what it gave.

    Attributes:
        cells: the cells of that mesh.
        result: the caller's result on it.
        estimate: the error estimate of that result (None: the pass ended without one).
        met: the estimate meets the tolerance.
        more: where it does not, the cells the next mesh would need (above TOL_CELLS[1]).
    """

    cells: int
    result: R
    estimate: float | None
    met: bool
    more: int | None = None


def doubled(history: list[tuple[int, float]]) -> int:
    """Twice the cells of the last mesh of ``history`` ((cells, estimate) of each mesh)."""
    return 2 * history[-1][0]


def refine(solve: Callable[[int, R | None], tuple[R, float | None]], tol: float,
           cells: int = TOL_CELLS[0],
           grow: Callable[[list[tuple[int, float]]], int] = doubled,
           history: list[tuple[int, float]] | None = None) -> Refined[R]:
    """The refinement loop: ``solve(cells, previous)`` is the result on a mesh of that many
    cells and the estimate of its error (inf where there is nothing to compare with yet; None
    where it ended without a result to check), ``previous`` the result on the mesh before
    (None on the first).  From ``cells`` the mesh goes to ``grow(history)`` cells (the
    (cells, estimate) of the meshes so far; default twice the cells) until the estimate is at
    most ``tol`` or None, or the next mesh would exceed TOL_CELLS[1] cells.  ``history``:
    the meshes of the loop before ``cells`` (a resumed loop continues as the uninterrupted
    one does); the list is extended in place, mesh by mesh."""
    history = [] if history is None else history
    previous = None
    while True:
        result, estimate = solve(cells, previous)
        if estimate is None or estimate <= tol:
            return Refined(cells, result, estimate, estimate is not None)
        history.append((cells, estimate))
        more = grow(history)
        if more > TOL_CELLS[1]:
            return Refined(cells, result, estimate, False, more)
        cells, previous = more, result


# --- steady states --------------------------------------------------------------------------
def refined(fine: SteadyStates, coarse: SteadyStates, parameter: str, target: float) -> Solution:
    """The state of ``coarse`` (solved at ``parameter`` = target) on the mesh of ``fine``:
    interpolated and solved by Newton at the target."""
    m = fine.model
    m.load_state(coarse.model)
    m.set_scalar("depth", coarse.model.scalar("depth"))
    sys_, cont = fine.system("depth")
    p = cont.solve_at(sys_.get(), target, fine.column(sys_, parameter))
    return Solution(p.values, p.newton_its, 0, [p.values])


def solve_to_tolerance(params: Parameters, parameter: str, target: float, tol: float,
                       near_mdot: float | None = None, degree: int = 2,
                       closures: ClosureSet = LUN_JOHNSON_JACKSON
                       ) -> tuple[SteadyStates, Solution]:
    """The steady state at ``parameter`` = target with mdot* to the relative accuracy ``tol``.

    Solved from a cold start on TOL_CELLS[0] cells, then on twice the cells at a time (the
    state carried over by interpolation and Newton at the target, :func:`refined`; a cold
    start where that fails) until two successive meshes agree: the error estimate of the finer
    mdot* is |mdot*_N - mdot*_2N| / mdot*_2N.  Returns the chute of the finer mesh and its
    solution (with ``error_estimate``); NoSteadyState where TOL_CELLS[1] cells do not meet tol.
    The chutes are of the closure set ``closures``.
    """
    if not (math.isfinite(tol) and 0 < tol < 1):
        raise ValueError(f"tol = {tol} must be in (0, 1)")

    def solve(cells: int, coarse: tuple[SteadyStates, Solution] | None
              ) -> tuple[tuple[SteadyStates, Solution], float]:
        chute = SteadyStates(params, Discretization(cells=cells, degree=degree), closures=closures)
        if coarse is None:
            return (chute, chute.solve(parameter, target, near_mdot=near_mdot)), math.inf
        try:
            sol = refined(chute, coarse[0], parameter, target)
        except ConvergenceError:
            sol = chute.solve(parameter, target, near_mdot=coarse[1].values["mdot"])
        mdot = sol.values["mdot"]
        return (chute, sol), abs(mdot - coarse[1].values["mdot"]) / abs(mdot)

    done = refine(solve, tol)
    if not done.met:
        raise NoSteadyState(f"tol = {tol:g} not met with {done.cells} cells (estimate "
                            f"{done.estimate:.3g})")
    chute, sol = done.result
    sol.error_estimate = done.estimate
    return chute, sol


# --- branches ---------------------------------------------------------------------------------
class BranchMarks:
    """What a mesh check of a branch needs from its march (:func:`branch_change`): each
    located fold and extremum with the points before and after it (``marks``) and the first and
    last points.  ``watch(items)`` passes the items of :meth:`SteadyStates.branch` through."""

    def __init__(self) -> None:
        self.marks: list[tuple[Event, Point, Point]] = []
        self.first: Point | None = None
        self.last: Point | None = None

    def watch(self, items: Iterator[Point | Event]) -> Iterator[Point | Event]:
        pending: list[Event] = []
        for item in items:
            if isinstance(item, Point):
                self.marks += [(e, self.last, item) for e in pending if self.last is not None]
                pending = []
                self.first = self.first or item
                self.last = item
            elif item.kind in ("fold", "max", "min"):
                pending.append(item)
            yield item


def branch_change(fine: SteadyStates, coarse: SteadyStates, label: str, hold: str | None,
                  marks: BranchMarks) -> float:
    """The largest relative change, from the mesh of ``coarse`` to that of ``fine``, of what
    the branch of ``coarse`` in ``label`` reports: at each fold the parameter and mdot*, at
    each extremum mdot* (each located anew on the fine mesh between its two neighbours, carried
    over by interpolation), and mdot* at the first and last points.  inf where an event
    is not found again or Newton fails on the fine mesh."""
    name = CONTINUATION[label].scalar
    fine_sys, cont = fine.system(name, hold or "depth")
    coarse_sys, _ = coarse.system(name, hold or "depth")
    m, c = fine.model, coarse.model
    names = [k for k, f in m.scalars.items() if f is fine_sys.parameter
             or any(f is g for g in fine_sys.columns)] + [hold or "depth"]

    def carried(p: Point) -> np.ndarray:
        coarse_sys.set(p.X)
        m.load_state(c)
        for key in names:
            m.set_scalar(key, c.scalar(key))
        return fine_sys.get()

    def change(a: float, b: float) -> float:
        return abs(a - b) / abs(b)

    worst = 0.0
    try:
        for event, before, after in marks.marks:
            Xa, Xb = carried(before), carried(after)
            a = cont.through(Xa, Xb - Xa)
            b = cont.through(Xb, Xb - Xa, arclength=a.arclength + cont.norm(Xb - Xa))
            found = cont.event_between(a, b, "fold" if event.kind == "fold" else event.name)
            if found is None:
                return math.inf
            worst = max(worst, change(event.point.values["mdot"], found.point.values["mdot"]))
            if event.kind == "fold":
                worst = max(worst, change(event.point.X[-1], found.point.X[-1]))
        for p in {id(q): q for q in (marks.first, marks.last) if q is not None}.values():
            q = cont.solve_at(carried(p), p.X[-1])
            worst = max(worst, change(p.values["mdot"], q.values["mdot"]))
    except ConvergenceError:
        return math.inf
    return worst


# --- transient runs ---------------------------------------------------------------------------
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


def run_to_tolerance(start: Callable[[int], Transient], tol: float, scheme: str = "bdf2",
                     t_final: float = math.inf, until_steady: bool = True,
                     steady_tol: float = 1e-9, policy: StepPolicy | None = None,
                     max_steps: int = 100000) -> Accuracy:
    """The cells and local error tolerance rtol for which mdot*(t~) of the run (``Transient.run``
    with these arguments) is accurate to ``tol`` relative to max |mdot*| over the run.

    ``start(cells)`` is the flow on that many cells in its initial state.  The time error is
    estimated against the same mesh at LOOSER times the rtol: with a global error ~ rtol^q,
    q >= TIME_ORDER_MIN (per-step error control of an order-p scheme gives p/(p + 1) once
    asymptotic), ``time`` = difference / (LOOSER^q_min - 1) bounds it.  rtol is first set so
    that this estimate is TIME_SHARE of tol by the law RTOL_LAW; the mesh is refined by
    :func:`refine` at that rtol until two successive meshes agree to the rest of tol (the
    estimate ``space`` is their difference, as in :func:`solve_to_tolerance`; it also holds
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

    def on_mesh(cells: int, coarse: tuple[np.ndarray, np.ndarray] | None
                ) -> tuple[tuple[np.ndarray, np.ndarray], float]:
        fine = series(cells, rtol)
        return fine, math.inf if coarse is None else difference(coarse, fine)

    mesh = refine(on_mesh, (1.0 - TIME_SHARE) * tol)
    if not mesh.met:
        raise ToleranceNotMet(f"tol = {tol:g} not met with {mesh.cells} cells (space "
                              f"estimate {mesh.estimate:.3g})")
    cells, fine, space = mesh.cells, mesh.result, mesh.estimate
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


# --- meshes fitted to the yield surfaces (docs/model.md 5a) ------------------------------
def yield_fit(chute: SteadyStates, disc: Discretization | None = None, gap: int = 1
              ) -> tuple[tuple[int, ...], np.ndarray]:
    """The yield surfaces of the state of ``chute``, S = N_f* sin(phi) (sign changes of the
    nodal S - N_f* sin(phi), interpolated linearly), as positions xi and the vertices of
    ``disc`` (default its mesh) nearest them; ValueError if there is none, or two are
    fewer than ``gap`` cells apart (a locked part or shear band thinner than that)."""
    m = chute.model
    prof = m.profiles()
    excess = prof["shear_stress"] - chute.closures.yield_stress(
        prof["normal_stress_frictional"], m.scalar("phi"))
    xi = prof["xi"]
    i = np.nonzero(np.diff(np.sign(excess)))[0]
    roots = xi[i] - excess[i] * (xi[i + 1] - xi[i]) / (excess[i + 1] - excess[i])
    disc = disc or m.disc
    eta = graded_points(disc)
    vertices = np.clip(np.argmin(np.abs(eta[None, :] - roots[:, None]), axis=1), 1,
                       disc.cells - 1)
    if len(roots) == 0:
        raise ValueError("no yield surface to fit")
    if np.any(np.diff(vertices) < gap):
        raise ValueError(f"{len(roots)} yield surfaces, two of them fewer than {gap} cells "
                         "apart")
    return tuple(int(k) for k in vertices), roots

def fitted(chute: SteadyStates, disc: Discretization | None = None, gap: int = 1) -> SteadyStates:
    """A chute of the parameters of ``chute`` on ``disc`` (default its mesh) whose vertices
    nearest the yield surfaces of its state follow them (ChuteModel ``yield_vertices``;
    :func:`yield_fit`, whose ValueError it raises), loaded with this state.  Its steady
    systems (depth, hold-up and parameter branches) have the vertex positions as unknowns;
    the time stepper does not take them."""
    vertices, roots = yield_fit(chute, disc, gap)
    fit = SteadyStates(chute.params, disc or chute.model.disc, yield_vertices=vertices,
                closures=chute.closures)
    for name, root in zip(fit.model.yield_names, roots):
        fit.model.set_scalar(name, float(root))
    fit.model.load_state(chute.model)
    return fit
