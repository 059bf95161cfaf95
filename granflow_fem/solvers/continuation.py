"""Pseudo-arclength continuation of a BorderedSystem with a parameter (physics-free).

The branch is X(s) = (state, scalars, lam) with arclength measured on the whole discrete vector
with the weight ``1/n`` on the finite-element dofs and 1 on the scalars and the parameter:

    ||dX||^2 = |dw|^2 / n + |ds|^2 + dlam^2.

Predictor: the tangent t, from [dR/dX; l_prev] t = e_last.  Corrector: Newton (PETSc SNES) on
[R(X) = 0; l . X = l . X_pred] with l = W t.  The step grows when Newton needs few iterations,
shrinks when it needs many, and a failed corrector halves the step and retries.

Folds (sign changes of dlam/ds) and extrema of monitored functionals (sign changes of
dphi/ds = grad(phi) . t) are bracketed between accepted points and located on the arclength
to ``refine_tol``: first at the stationary point of the cubic Hermite interpolant of lam (phi)
through the bracket's ends, then by the secant-Illinois method (:meth:`Continuation.locate`).  A fold can
also be solved for directly (:meth:`Continuation.fold_newton`): Newton on the minimally extended
system [R(X) = 0; g(X) = 0], where g is the parameter component of the tangent t(X) defined by
[dR/dX; l] t = e_last, which vanishes exactly at a turning point.

Curves of such points in two parameters are in :mod:`granflow_fem.solvers.extended`.

A march can be checkpointed (:func:`save_checkpoint`, :func:`load_checkpoint`): an accepted point
with its tangent and the next step size is all it needs to continue exactly as it would have.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from ..core.errors import ConvergenceError, ParameterError
from ..core.files import atomic_savez
from .bordered import BorderedSystem, mumps_workspace


@dataclass
class StepControl:
    """Arclength step policy.

    Attributes:
        ds: first step; ds_min, ds_max: bounds; target_its: Newton iterations aimed at;
        grow, shrink: factors applied when the corrector is easy / hard or fails.
        drift: distance (weighted norm) aimed at between predictor and corrected point.  The
            distance is c ds^2 with c the curvature of the branch, so the next step is
            ds sqrt(drift / distance) (within shrink..grow): steps follow the curvature, which
            rises steeply towards a fold, before Newton gets slow there; a step whose distance
            exceeds 4 drift is rejected.  None: steps by Newton iterations alone.
        contraction: a march corrector gives up once a Newton iteration reduces the residual
            by less than this factor (BorderedSystem.solve); None: it runs to its limit.
    """

    ds: float = 0.1
    ds_min: float = 1e-7
    ds_max: float = 2.0
    target_its: int = 4
    grow: float = 1.6
    shrink: float = 0.5
    drift: float | None = None
    contraction: float | None = None


@dataclass
class Point:
    """An accepted point of the branch: the unknowns, the tangent and the arclength.

    Attributes:
        step: the arclength step the march takes next from this point (None off a march).
    """

    X: np.ndarray
    tangent: np.ndarray
    arclength: float
    newton_its: int
    values: dict = field(default_factory=dict)
    step: float | None = None


@dataclass
class Event:
    """A located fold (kind "fold"), extremum of a functional (kind "max"/"min") or an end.

    Attributes:
        kind, name: what was found ("fold"/"parameter", "max"/"mdot", ...).
        point: the located (or, for an end, the last) point of the branch.
        message: for an end, why the branch ends there.
        values: for an end, values extrapolated beyond the last point (e.g. an asymptote).
    """

    kind: str
    name: str
    point: Point
    message: str = ""
    values: dict = field(default_factory=dict)


class Continuation:
    """Trace a branch of R(X) = 0 in the parameter column of ``system``.

    Args:
        system: a BorderedSystem built with ``parameter=...``.
        functionals: name -> callable returning the gradient dphi/dX at the current state;
            extrema of these are located along the branch.
        evaluate: callable returning a dict of values stored with each point.
        admissible: callable saying why unknowns X are no state of the problem (far outside
            the window of its states), None if they are; a corrected point it refuses is a
            failed correction (:meth:`_values`).
    """

    def __init__(self, system: BorderedSystem, functionals: dict[str, Callable] | None = None,
                 evaluate: Callable[[], dict] | None = None, control: StepControl | None = None,
                 refine_tol: float = 1e-10,
                 admissible: Callable[[np.ndarray], str | None] | None = None) -> None:
        if system.parameter is None:
            raise ValueError("the system needs a parameter column")
        self.sys = system
        self.functionals = functionals or {}
        self.evaluate = evaluate or (lambda: {})
        self.admissible = admissible
        self.control = control or StepControl()
        self.refine_tol = refine_tol
        self._ksp: PETSc.KSP | None = None
        n = system.n
        self.weight = np.ones(system.m)
        self.weight[:n] = 1.0 / n

    # --- linear algebra helpers --------------------------------------------------------
    def _fix(self, column: int, value: float) -> None:
        """The arclength row becomes X[column] = value."""
        s = self.sys
        s.arclength[:] = 0.0
        s.arclength[column] = 1.0
        s.arclength_rhs = value

    def norm(self, v: np.ndarray) -> float:
        with np.errstate(over="ignore"):         # a diverged iterate has an infinite norm
            return math.sqrt(float(np.sum(self.weight * v * v)))

    def tangent(self, X: np.ndarray, previous: np.ndarray, reuse: bool = False) -> np.ndarray:
        """Unit tangent at the solution X, oriented along ``previous`` (t . W previous > 0).

        ``reuse``: the last Newton matrix (at the last-but-one iterate, bordered by the same row
        W previous) and its factorization stand in for dR/dX at X: the tangent then costs one
        back-substitution, and is accurate to the size of the last Newton correction.
        """
        s = self.sys
        s.arclength[:] = self.weight * previous
        rhs = np.zeros(s.m)
        rhs[-1] = 1.0
        if reuse:
            t = s.solve_linear(rhs)
        else:
            s.jacobian(X)
            t = self._solve(rhs)
        return t / self.norm(t)

    def solve_at(self, X0: np.ndarray, value: float, column: int = -1) -> Point:
        """Newton from X0 with the unknown X[column] fixed at value (default: the parameter;
        another column, e.g. an unknown scalar, frees the parameter instead)."""
        X0 = X0.copy()
        X0[column] = value
        self._fix(column, value)
        its = self.sys.solve(X0)
        X = self.sys.get()
        values = self._values(X, X0)
        e = np.zeros(self.sys.m)
        e[-1] = 1.0
        return Point(X, self.tangent(X, e), 0.0, its, values)

    def _values(self, X: np.ndarray, start: np.ndarray) -> dict:
        """The values (``evaluate``) at the corrected unknowns X, the current state.
        ConvergenceError, with the state set back to ``start`` (where Newton began), if X is
        no state of the problem: not finite, refused by ``admissible`` (a Newton that ran away
        far outside the window of states, where a relative test of its correction means
        nothing), or with values that cannot be evaluated there (a math domain error)."""
        why = None if np.all(np.isfinite(X)) else "its state is not finite"
        if why is None and self.admissible is not None:
            why = self.admissible(X)
        if why is None:
            try:
                return self.evaluate()
            except ParameterError:
                raise
            except (ValueError, ArithmeticError) as err:
                why = f"its values cannot be evaluated there ({err})"
        self.sys.set(start)
        raise ConvergenceError(f"corrector refused: {why}")

    def _correct(self, base: Point, ds: float, exact: bool = True) -> Point:
        """The point at arclength ds from base: Newton from the predictor on the arclength row
        W t_base; ``exact=False`` (march steps) stops Newton where the step would be rejected
        and reuses its last matrix for the tangent (refinements need the exact tangent)."""
        s = self.sys
        pred = base.X + ds * base.tangent
        s.arclength[:] = self.weight * base.tangent
        s.arclength_rhs = float(s.arclength @ pred)
        give_up = {} if exact or self.control.contraction is None \
            else {"contraction": self.control.contraction}
        its = s.solve(pred, max_it=None if exact else self._max_its(), **give_up)
        X = s.get()
        values = self._values(X, pred)
        reuse = not exact and its > 0
        return Point(X, self.tangent(X, base.tangent, reuse), base.arclength + ds, its, values)

    def _max_its(self) -> int:
        """The most Newton iterations an accepted march step may take."""
        return 2 * self.control.target_its + 2

    # --- the march ---------------------------------------------------------------------
    def march(self, start: Point, stop: Callable[[Point], bool], max_points: int = 2000,
              direction: float = 1.0, ds: float | None = None, include_start: bool = True,
              events: bool = True) -> Iterator[Point | Event]:
        """Yield accepted points and located events until ``stop(point)`` or max_points.

        Args:
            start: the first point; its tangent (times ``direction``) gives the way to go.
            stop: called on each new point after it is yielded; True ends the march.
            ds: the first step (default ``control.ds``); a resumed march passes ``start.step``.
            include_start: yield ``start`` first (a resumed march has yielded it already).
            events: locate folds and extrema (False: points only).

        Every yielded point carries in ``step`` the step the march takes next, so that a march
        restarted from it (``ds=point.step, include_start=False``) repeats this one exactly.
        Raises ConvergenceError, with the last corrector's failure, if the step falls below
        ds_min.
        """
        c = self.control
        ds = c.ds if ds is None else ds
        if direction < 0:
            start = Point(start.X, -start.tangent, start.arclength, start.newton_its, start.values)
        prev = start
        prev.step = ds
        prev_rates = self._rates(prev) if events else {}
        if include_start:
            yield prev
        for _ in range(max_points):
            while True:
                try:
                    point = self._correct(prev, ds, exact=False)
                    factor = self._check_step(prev, point, ds)
                    break
                except ConvergenceError as err:
                    ds *= c.shrink
                    if ds < c.ds_min:
                        raise ConvergenceError(
                            f"continuation stalled at parameter {prev.X[-1]:.6g} "
                            f"(step below {c.ds_min:g}; last corrector: {err})") from None
            rates = self._rates(point) if events else {}
            for name in rates:
                if rates[name] * prev_rates[name] < 0:
                    yield self._refine(prev, point, name, prev_rates[name], rates[name])
            ds = min(max(ds * factor, c.ds_min), c.ds_max)
            point.step = ds
            yield point
            if stop(point):
                return
            prev, prev_rates = point, rates

    def _check_step(self, a: Point, b: Point, ds: float) -> float:
        """The factor for the next step (StepControl), after rejecting a corrector that may
        have jumped to another branch (it reversed the tangent, needed many Newton
        iterations, or landed far from the predictor) or that followed too strong a curvature
        (distance from the predictor above 4 ``drift``)."""
        c = self.control
        drift = self.norm(b.X - (a.X + ds * a.tangent))
        if (float(np.sum(self.weight * a.tangent * b.tangent)) < 0.0
                or b.newton_its > self._max_its() or drift > 0.5 * ds
                or (c.drift is not None and drift > 4.0 * c.drift)):
            raise ConvergenceError("corrector rejected")
        factor = c.grow if b.newton_its <= c.target_its else \
            c.shrink if b.newton_its > c.target_its + 2 else 1.0
        if c.drift is not None:
            factor = min(factor, max(math.sqrt(c.drift / max(drift, 1e-300)), c.shrink))
        return factor

    def through(self, X: np.ndarray, direction: np.ndarray, arclength: float = 0.0) -> Point:
        """The point of the branch on the hyperplane through X normal to W ``direction`` (a
        state of the branch given on another discretization, say), its tangent oriented
        along ``direction``, labelled with ``arclength``."""
        base = Point(X, direction / self.norm(direction), arclength, 0)
        return self._correct(base, 0.0)

    def event_between(self, a: Point, b: Point, name: str) -> Event | None:
        """The fold (``name`` "fold") or extremum of the functional ``name`` between the
        points a and b, located; None if its rate has the same sign at both."""
        fa, fb = self._rates(a)[name], self._rates(b)[name]
        return self._refine(a, b, name, fa, fb) if fa * fb < 0 else None

    # --- events ------------------------------------------------------------------------
    def _rates(self, point: Point) -> dict[str, float]:
        """d(quantity)/ds at the point: the parameter (folds) and each functional."""
        rates = {"fold": float(point.tangent[-1])}
        if self.functionals:
            self.sys.set(point.X)
            for name, gradient in self.functionals.items():
                rates[name] = float(gradient() @ point.tangent)
        return rates

    def _refine(self, a: Point, b: Point, name: str, fa: float, fb: float) -> Event:
        """Locate the zero of d(name)/ds between a and b, where its values are fa and fb."""
        best = self.locate(a, b, lambda p: self._rates(p)[name], fa, fb,
                           value=self._value(name, a, b))
        if name == "fold":
            return Event("fold", "parameter", best)
        return Event("max" if fa > 0 else "min", name, best)

    def _value(self, name: str, a: Point, b: Point) -> Callable[[Point], float] | None:
        """The quantity whose rate along the branch is ``self._rates(point)[name]``, as a
        function of a point: the parameter (folds) or the functional's value that the
        evaluator stores with each point under its name; None if a or b lacks it."""
        if name == "fold":
            return lambda p: float(p.X[-1])
        if name in a.values and name in b.values:
            return lambda p: float(p.values[name])
        return None

    def locate(self, a: Point, b: Point, f: Callable[[Point], float], fa: float, fb: float,
               ftol: float = 0.0, max_its: int = 60,
               value: Callable[[Point], float] | None = None) -> Point:
        """The point of the branch between a and b where f vanishes (fa, fb: f at a and b, of
        opposite signs), to ``refine_tol`` in arclength (relative to the arclength from a to b)
        or until |f| <= ftol.

        The iterates are those of regula falsi on the arclength, Illinois variant, except the
        first with ``value`` (f is its rate d(value)/ds, as for a fold or an extremum): the
        stationary point of the cubic Hermite interpolant of value through both ends (their
        values and rates), O(h^3) from the zero for a bracket of length h where the secant is
        O(h^2).  Each iterate is corrected from the nearer end of the bracket, so that Newton
        starts close to it.  The iteration stops once the next iterate would move the last one
        by less than the tolerance: the last one is then located to it (the updates shrink
        superlinearly), and the correction that would only confirm it is saved."""
        tol = self.refine_tol * (1.0 + abs(b.arclength - a.arclength))
        for its in range(max_its):
            if abs(b.arclength - a.arclength) <= tol or abs(fb) <= ftol:
                break
            if value is None or its:
                sm = b.arclength - fb * (b.arclength - a.arclength) / (fb - fa)
            else:
                sm = hermite_zero(a.arclength, b.arclength, value(a), value(b), fa, fb)
            if its and abs(sm - b.arclength) <= tol:
                break
            near = a if abs(sm - a.arclength) < abs(sm - b.arclength) else b
            best = self._correct(near, sm - near.arclength)
            fm = f(best)
            if fm * fb < 0:
                a, fa = b, fb
            else:
                fa *= 0.5
            b, fb = best, fm
            if fm == 0.0:
                break
        return b

    # --- direct fold solve -----------------------------------------------------------------
    def fold_newton(self, guess: Point, tol: float = 1e-11, max_its: int = 20,
                    fd_step: float = 1e-6) -> Point:
        """Solve for the fold near ``guess`` directly (Newton on the minimally extended system).

        Unknowns X (state, scalars and the parameter), equations R(X) = 0 and g(X) = 0 with
        g = t_lam, the parameter component of t solving [dR/dX; l] t = e_last (l = W t_guess
        fixed): t is the kernel direction of dR/dX, and at a turning point it has no parameter
        component.  The derivative of g is -psi^T d(dR/dX t)/dX with [dR/dX; l]^T psi = e_last;
        that second derivative of R is taken as a central difference of (dR/dX)^T psi at
        X -+ eps t, so the Newton matrix is approximate but g itself, hence the located fold, is
        exact (to the Newton tolerance).

        Returns the fold point (its tangent from the converged state).  Raises ConvergenceError
        if Newton does not converge to ``tol`` in the weighted norm.
        """
        s = self.sys
        X = guess.X.copy()
        row = self.weight * guess.tangent
        e = np.zeros(s.m)
        e[-1] = 1.0
        for its in range(1, max_its + 1):
            s.arclength[:] = row
            s.jacobian(X)
            t = self._solve(e)
            psi = self._solve(e, transpose=True)
            psi[-1] = 0.0                                 # only the rows of R
            eps = fd_step / max(self.norm(t), 1e-300)
            s.jacobian(X + eps * t)
            hp = self._mult_transpose(psi)
            s.jacobian(X - eps * t)
            hm = self._mult_transpose(psi)
            s.arclength[:] = -(hp - hm) / (2.0 * eps)    # dg/dX as the last row
            R = s.residual(X)[:-1]
            s.jacobian(X)
            dX = self._solve(-np.concatenate([R, [t[-1]]]))
            X = X + dX
            if not math.isfinite(self.norm(X)):       # ran away (or its norm overflows)
                break
            if converged(self.norm(dX), self.norm(guess.X), self.norm(X), tol):
                s.set(X)
                values = self._values(X, guess.X)
                return Point(X, self.tangent(X, guess.tangent), guess.arclength, its, values)
        s.set(guess.X)
        raise ConvergenceError(f"fold Newton did not converge in {its} iterations "
                               f"(last correction {self.norm(dX):.3e})")

    def _solve(self, rhs: np.ndarray, transpose: bool = False, refine: int = 1) -> np.ndarray:
        """Solve A y = rhs (or A^T y = rhs) with the last assembled Jacobian A of the system.

        LU in the natural ordering, so that the dense border rows and columns are eliminated
        last: a fill-reducing ordering may pivot on the parameter column's diagonal, which
        vanishes at a fold (zero pivot, or residuals of 1e-6 in the tangent there); a system
        that needs pivoting anyway uses its own pivoting LU (MUMPS).  One step of iterative
        refinement follows.
        """
        A = self.sys.A
        if self._ksp is None:
            self._ksp = PETSc.KSP().create(PETSc.COMM_SELF)
            self._ksp.setType("preonly")
            pc = self._ksp.getPC()
            pc.setType("lu")
            pc.setFactorSolverType(self.sys.lu)
            if self.sys.lu == "petsc":
                pc.setFactorOrdering(ord_type="natural")
            mumps_workspace(pc, A, self.sys.prefix + "tangent_")
        self._ksp.setOperators(A)
        b, y = A.createVecs()
        r, dy = A.createVecs()
        apply = self._ksp.solveTranspose if transpose else self._ksp.solve
        mult = A.multTranspose if transpose else A.mult
        b.array[:] = rhs
        apply(b, y)
        if self._ksp.getConvergedReason() < 0:     # a zero pivot: no tangent, not a NaN one
            raise ConvergenceError("singular bordered matrix (zero pivot in its LU)")
        for _ in range(refine):
            mult(y, r)
            r.aypx(-1.0, b)                                # r = b - A y
            apply(r, dy)
            y.axpy(1.0, dy)
        return y.array_r.copy()

    def _mult_transpose(self, v: np.ndarray) -> np.ndarray:
        """A^T v with the last assembled Jacobian A."""
        A = self.sys.A
        x, y = A.createVecs()
        x.array[:] = v
        A.multTranspose(x, y)
        return y.array_r.copy()


def converged(correction: float, start: float, iterate: float, tol: float) -> bool:
    """Newton's test on the (weighted) norms of its last correction, of the unknowns it
    started from and of its iterate: the correction is below ``tol`` relative to 1 plus the
    smaller of the two, so that an iterate that ran away (its norm huge, or inf where its
    square overflows) cannot pass it by its own size."""
    return correction <= tol * (1.0 + min(start, iterate))


def hermite_zero(sa: float, sb: float, va: float, vb: float, ga: float, gb: float) -> float:
    """The arclength in [sa, sb] where the derivative of the cubic Hermite interpolant of a
    quantity with values va, vb and rates ga, gb (of opposite signs) at sa, sb vanishes: the
    stationary point (fold, extremum) of the quantity to O(h^3) for a bracket of length h,
    where the secant of the rates is O(h^2)."""
    h = sb - sa
    slope = (vb - va) / h
    # p'(sa + t h) = A t^2 + B t + C on t in [0, 1], with p'(0) = ga and p'(1) = gb
    A, B, C = 3.0 * (ga + gb - 2.0 * slope), 6.0 * slope - 4.0 * ga - 2.0 * gb, ga
    t = ga / (ga - gb)                                     # the secant's zero: the fallback
    if abs(A) > 1e-12 * (abs(B) + abs(C)):
        root = math.sqrt(max(B * B - 4.0 * A * C, 0.0))
        q = -0.5 * (B + math.copysign(root, B))
        for cand in (q / A, C / q if q != 0.0 else math.nan):
            if 0.0 <= cand <= 1.0:
                t = cand
                break
    elif B != 0.0:
        t = min(max(-C / B, 0.0), 1.0)
    return sa + t * h


def save_checkpoint(path: str, point: Point, meta: dict) -> None:
    """Write the state a march needs to continue from ``point`` (X, tangent, the arclength
    under the key "s", step) and ``meta`` (JSON-serializable) to ``path`` atomically (a crash
    leaves the previous file)."""
    atomic_savez(path, X=point.X, tangent=point.tangent, s=point.arclength,
                 newton_its=point.newton_its,
                 step=np.nan if point.step is None else point.step, meta=json.dumps(meta))


def load_checkpoint(path: str) -> tuple[Point, dict]:
    """The point and ``meta`` written by :func:`save_checkpoint`."""
    with np.load(path) as data:
        step = float(data["step"])
        point = Point(data["X"].copy(), data["tangent"].copy(), float(data["s"]),
                      int(data["newton_its"]), step=None if math.isnan(step) else step)
        return point, json.loads(str(data["meta"]))


def save_points(path: str, points: list[Point]) -> None:
    """Write a list of points (X, tangent, s, newton_its, step, values) atomically; a
    concurrent writer or a crash leaves a complete file or none."""
    atomic_savez(path, X=np.array([p.X for p in points]),
                 tangent=np.array([p.tangent for p in points]),
                 s=[p.arclength for p in points], newton_its=[p.newton_its for p in points],
                 step=[np.nan if p.step is None else p.step for p in points],
                 values=json.dumps([{k: float(v) for k, v in p.values.items()} for p in points]))


def load_points(path: str) -> list[Point]:
    """The points written by :func:`save_points`."""
    with np.load(path) as data:
        values = json.loads(str(data["values"]))
        return [Point(X.copy(), t.copy(), float(s), int(its), v,
                      None if math.isnan(step) else float(step))
                for X, t, s, its, step, v in zip(data["X"], data["tangent"], data["s"],
                                                 data["newton_its"], data["step"], values)]
