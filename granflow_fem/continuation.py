"""Pseudo-arclength continuation of a BorderedSystem with a parameter (physics-free).

The branch is X(s) = (state, scalars, lam) with arclength measured on the whole discrete vector
with the weight ``1/n`` on the finite-element dofs and 1 on the scalars and the parameter:

    ||dX||^2 = |dw|^2 / n + |ds|^2 + dlam^2.

Predictor: the tangent t, from [dR/dX; l_prev] t = e_last.  Corrector: Newton (PETSc SNES) on
[R(X) = 0; l . X = l . X_pred] with l = W t.  The step grows when Newton needs few iterations,
shrinks when it needs many, and a failed corrector halves the step and retries.

Folds (sign changes of dlam/ds) and extrema of monitored functionals (sign changes of
dphi/ds = grad(phi) . t) are bracketed between accepted points and refined by the secant-
Illinois method on the arclength until the quantity is located to ``refine_tol``.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from .solver import BorderedSystem, ConvergenceError


@dataclass
class StepControl:
    """Arclength step policy.

    Attributes:
        ds: first step; ds_min, ds_max: bounds; target_its: Newton iterations aimed at;
        grow, shrink: factors applied when the corrector is easy / hard or fails.
    """

    ds: float = 0.1
    ds_min: float = 1e-7
    ds_max: float = 2.0
    target_its: int = 4
    grow: float = 1.6
    shrink: float = 0.5


@dataclass
class Point:
    """An accepted point of the branch: the unknowns, the tangent and the arclength."""

    X: np.ndarray
    tangent: np.ndarray
    s: float
    newton_its: int
    values: dict = field(default_factory=dict)


@dataclass
class Event:
    """A located fold (kind "fold") or extremum of a functional (kind "max"/"min")."""

    kind: str
    name: str
    point: Point


class Continuation:
    """Trace a branch of R(X) = 0 in the parameter column of ``system``.

    Args:
        system: a BorderedSystem built with ``parameter=...``.
        functionals: name -> callable returning the gradient dphi/dX at the current state;
            extrema of these are located along the branch.
        evaluate: callable returning a dict of values stored with each point.
    """

    def __init__(self, system: BorderedSystem, functionals: dict[str, Callable] | None = None,
                 evaluate: Callable[[], dict] | None = None, control: StepControl | None = None,
                 refine_tol: float = 1e-10) -> None:
        if system.parameter is None:
            raise ValueError("the system needs a parameter column")
        self.sys = system
        self.functionals = functionals or {}
        self.evaluate = evaluate or (lambda: {})
        self.control = control or StepControl()
        self.refine_tol = refine_tol
        n = system.n
        self.weight = np.ones(system.m)
        self.weight[:n] = 1.0 / n

    # --- linear algebra helpers --------------------------------------------------------
    def _fix_parameter(self, value: float) -> None:
        s = self.sys
        s.arclength[:] = 0.0
        s.arclength[-1] = 1.0
        s.arclength_rhs = value

    def norm(self, v: np.ndarray) -> float:
        return math.sqrt(float(np.sum(self.weight * v * v)))

    def tangent(self, X: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Unit tangent at the solution X, oriented along ``previous`` (t . W previous > 0)."""
        s = self.sys
        s.arclength[:] = self.weight * previous
        s.jacobian(X)
        rhs = np.zeros(s.m)
        rhs[-1] = 1.0
        t = s.solve_linear(rhs)
        return t / self.norm(t)

    def solve_at(self, X0: np.ndarray, value: float) -> Point:
        """Newton at a fixed parameter value from X0."""
        X0 = X0.copy()
        X0[-1] = value
        self._fix_parameter(value)
        its = self.sys.solve(X0)
        X = self.sys.get()
        e = np.zeros(self.sys.m)
        e[-1] = 1.0
        return Point(X, self.tangent(X, e), 0.0, its, self.evaluate())

    def _correct(self, base: Point, ds: float) -> Point:
        s = self.sys
        pred = base.X + ds * base.tangent
        s.arclength[:] = self.weight * base.tangent
        s.arclength_rhs = float(s.arclength @ pred)
        its = s.solve(pred)
        X = s.get()
        return Point(X, self.tangent(X, base.tangent), base.s + ds, its, self.evaluate())

    # --- the march ---------------------------------------------------------------------
    def march(self, start: Point, stop: Callable[[Point], bool], max_points: int = 2000,
              direction: float = 1.0) -> Iterator[Point | Event]:
        """Yield accepted points and located events until ``stop(point)`` or max_points.

        Raises ConvergenceError if the step falls below ds_min.
        """
        c = self.control
        ds = c.ds
        if direction < 0:
            start = Point(start.X, -start.tangent, start.s, start.newton_its, start.values)
        prev = start
        prev_rates = self._rates(prev)
        yield prev
        for _ in range(max_points):
            while True:
                try:
                    point = self._correct(prev, ds)
                    self._check_step(prev, point, ds)
                    break
                except ConvergenceError:
                    ds *= c.shrink
                    if ds < c.ds_min:
                        raise ConvergenceError(
                            f"continuation stalled at parameter {prev.X[-1]:.6g} "
                            f"(step below {c.ds_min:g})") from None
            rates = self._rates(point)
            for name in rates:
                if rates[name] * prev_rates[name] < 0:
                    yield self._refine(prev, point, name, prev_rates[name], rates[name])
            yield point
            if stop(point):
                return
            if point.newton_its <= c.target_its:
                ds = min(ds * c.grow, c.ds_max)
            elif point.newton_its > c.target_its + 2:
                ds = max(ds * c.shrink, c.ds_min)
            prev, prev_rates = point, rates

    def _check_step(self, a: Point, b: Point, ds: float) -> None:
        """Reject a corrector that may have jumped to another branch: it reversed the tangent,
        needed many Newton iterations, or landed far from the predictor."""
        drift = self.norm(b.X - (a.X + ds * a.tangent))
        if (float(np.sum(self.weight * a.tangent * b.tangent)) < 0.0
                or b.newton_its > 2 * self.control.target_its + 2 or drift > 0.5 * ds):
            raise ConvergenceError("corrector rejected")

    # --- events ------------------------------------------------------------------------
    def _rates(self, point: Point) -> dict[str, float]:
        """d(quantity)/ds at the point: the parameter (folds) and each functional."""
        rates = {"fold": float(point.tangent[-1])}
        if self.functionals:
            self.sys.set(point.X)
            for name, gradient in self.functionals.items():
                rates[name] = float(gradient() @ point.tangent)
        return rates

    def _refine(self, a: Point, b: Point, name: str, fa: float, fb: float,
                max_its: int = 60) -> Event:
        """Locate the zero of d(name)/ds between a and b, where its values are fa and fb
        (regula falsi, Illinois variant, on the arclength from a)."""
        f0 = fa
        sa, sb = 0.0, b.s - a.s
        best = b
        for _ in range(max_its):
            if abs(sb - sa) <= self.refine_tol * (1.0 + abs(b.s - a.s)):
                break
            sm = sb - fb * (sb - sa) / (fb - fa)
            best = self._correct(a, sm)
            fm = self._rates(best)[name]
            if fm == 0.0:
                break
            if fm * fb < 0:
                sa, fa = sb, fb
            else:
                fa *= 0.5
            sb, fb = sm, fm
        if name == "fold":
            return Event("fold", "parameter", best)
        return Event("max" if f0 > 0 else "min", name, best)


def progress(message: str, stream=sys.stderr) -> None:
    """One updating status line on a terminal (nothing when not a terminal)."""
    if stream.isatty():
        stream.write("\r\033[K" + message)
        stream.flush()
