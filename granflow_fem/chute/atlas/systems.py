"""The systems of the atlas on one mesh, and the curves traced in them.

A curve of one kind is the solution set of the extended system [R = 0; g = 0] in (state, A, mu)
(``granflow_fem.solvers.extended.ExtendedSystem``: R the steady residual, g = grad(phi) . t with
t the kernel direction of the Jacobian, phi = A, mdot* or H, mu the parameter ``over``), continued
by pseudo-arclength.  :class:`CurveSystems` holds one chute, its one-parameter branch in h/d and
the extended system of each kind on one mesh, and moves states between them: a branch point to
a curve point, a curve state into the chute, a curve state onto another mesh (a plain one, or one
fitted to the yield surfaces of the state).  A :class:`Curve` remembers on which mesh's systems
each of its points lies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...core.errors import ConvergenceError
from ...core.parameters import CONTINUATION, Parameters
from ...discretize.model import Discretization
from ...solvers.continuation import Point, StepControl
from ...solvers.extended import CurveContinuation, Curvature, ExtendedSystem
from ..refine import fitted
from ..steady import LOCKED, SteadyStates

FIT_GAP = (4, 6)          # fitted meshes keep yield surfaces 4 cells apart; the plain mesh is
                          # fitted where they are 6 apart (hysteresis against refit cycles)
REACH = 1.0               # a corrected curve state is refused (a failed correction) where h/d
                          # is not positive or h/d or over lies beyond the window or the range
                          # by more than REACH times its width: far past where a curve ends


def finite(p: Point) -> Point:
    """``p``, or ConvergenceError if its state or tangent is not finite (a failed linear solve
    of the one-parameter continuation, e.g. a zero pivot at a located fold, leaves inf in the
    tangent: seeds and checks must not use it)."""
    if not (np.all(np.isfinite(p.X)) and np.all(np.isfinite(p.tangent))):
        raise ConvergenceError(f"non-finite branch tangent at h/d = {p.X[-1]:.6g} (a failed "
                               f"linear solve)")
    return p


@dataclass
class Curve:
    """One continued curve: its points (values with the parameter under its name), the cusps
    on it and its two ends (each with ``reason``); ``states`` the unknowns Y and the kernel
    reference of each point (to solve on the curve again) in the systems of its ``owners``
    entry, the systems that traced it (the atlas itself or a copy on a fitted mesh)."""

    kind: str
    points: list[dict] = field(default_factory=list)
    cusps: list[dict] = field(default_factory=list)
    ends: list[dict] = field(default_factory=list)
    states: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)
    corners: list[dict] = field(default_factory=list)
    owners: list[CurveSystems] = field(default_factory=list, repr=False)


class CurveSystems:
    """The one-parameter branch in h/d and the extended system of each kind of curve over
    ``over`` in [lower, upper], h/d in ``depth_range``, on the mesh of ``chute`` (whose
    ``over`` is overridden along the curves)."""

    def __init__(self, params: Parameters, over: str, lower: float, upper: float,
                 depth_range: tuple[float, float], chute: SteadyStates) -> None:
        self.params, self.over, self.lower, self.upper = params, over, lower, upper
        self.depth_range = depth_range
        self.chute = chute
        self.name, self.scale = CONTINUATION[over].scalar, CONTINUATION[over].scale(params)
        self.base, self.branch_cont = self.chute.system("depth")
        m = self.chute.model
        mu = m.scalars[self.name]
        n = self.base.n
        holdup_index = n + self.base.columns.index(m.scalars["H"])

        def unit_holdup() -> np.ndarray:
            e = np.zeros(self.base.m)
            e[holdup_index] = 1.0
            return e

        self.holdup_index = holdup_index
        # kind -> (gradient of phi, phi in UFL where it is nonlinear in the unknowns)
        gradients = {"depth_fold": (None, None),
                     "mdot_extremum": (self.branch_cont.functionals["mdot"],
                                       m.functionals["mdot"]),
                     "holdup_extremum": (unit_holdup, None)}
        curvature = Curvature(self.base, mu)
        self.curves_of = {k: CurveContinuation(
            ExtendedSystem(self.base, mu, g, phi, curvature, tol=1e-9), evaluate=self._evaluate,
            control=StepControl(ds=0.02, ds_min=1e-5, ds_max=0.5), admissible=self._admissible)
            for k, (g, phi) in gradients.items()}

    def _evaluate(self) -> dict:
        m = self.chute.model
        return dict(m.evaluate(), **{self.over: m.scalar(self.name) / self.scale})

    def _admissible(self, Y: np.ndarray) -> str | None:
        """Why the curve state Y = (X, over) is far outside the window of the curves' states
        (REACH), or None: a Newton that ran away (h/d 3e174) is no curve point."""
        depth, value = float(Y[-2]), float(Y[-1]) / self.scale
        lo, hi = self.depth_range
        if not 0.0 < depth <= hi + REACH * (hi - lo):
            return f"h/d = {depth:.3g} is far outside the window [{lo:g}, {hi:g}]"
        span = REACH * (self.upper - self.lower)
        if not self.lower - span <= value <= self.upper + span:
            return (f"{self.over} = {value:.3g} is far outside the range "
                    f"[{self.lower:g}, {self.upper:g}]")
        return None

    def _set_over(self, value: float) -> None:
        """Load the parameter set with ``over`` = value into the chute (user units)."""
        self.chute.params = CONTINUATION[self.over].at(self.params, value)

    def _row(self, p: Point) -> dict:
        v = p.values
        return {k: float(v[k]) for k in (self.over, "depth", "mdot", "holdup")}

    # --- curve points -----------------------------------------------------------------------
    def _start(self, kind: str, seed: Point, value: float) -> Point:
        """The curve point at ``over`` = value from a branch point near it (Newton on the
        extended system at fixed mu)."""
        cont = self.curves_of[kind]
        cont.sys.reference = self.branch_cont.weight * seed.tangent / \
            self.branch_cont.norm(seed.tangent)
        Y = np.concatenate([seed.X, [value * self.scale]])
        return cont.solve_at(Y, value * self.scale)

    def _solve_on(self, curve: Curve, index: int, value: float) -> Point:
        """The point of ``curve`` at ``over`` = value, by Newton from its point ``index``."""
        cont = curve.owners[index].curves_of[curve.kind]
        Y, cont.sys.reference = curve.states[index]
        return cont.solve_at(Y, value * self.scale)

    def _leaves(self, p: Point) -> str | None:
        """Why ``p`` is past the end of the curve, or None."""
        v = p.values
        value = v[self.over]
        lo, hi = self.depth_range
        if not (math.isfinite(v["mdot"]) and math.isfinite(v["depth"])):
            return "the layer accelerates: mdot* and h/d diverge"
        if v["depth"] < lo or v["depth"] > hi:
            return f"state out of reach: h/d leaves the window [{lo:g}, {hi:g}]"
        if value < self.lower or value > self.upper:
            return f"{self.over} leaves the range [{self.lower:g}, {self.upper:g}]"
        if 1.0 - v["nu_mean"] / self.chute.model.nu0 < LOCKED:
            return "the layer locks (nu -> nu0): it arrests"
        if v["mdot"] < 1e-10 or v["T_base"] < 1e-12:
            return "the layer arrests (mdot* or T* at the plane -> 0)"
        return None

    def _clip(self, cont: CurveContinuation, inside: Point, outside: Point, reason: str) -> Point:
        """The curve point exactly on the boundary crossed between ``inside`` and ``outside``
        (the range of ``over``); other ends keep the last point inside."""
        value = outside.values[self.over]
        bound = self.lower if value < self.lower else self.upper if value > self.upper else None
        if bound is None or "range" not in reason:
            return inside
        try:
            return cont.solve_at(inside.X, bound * self.scale)
        except ConvergenceError:
            return inside

    # --- other meshes -------------------------------------------------------------------------
    def _load(self, Y: np.ndarray) -> float:
        """Load a curve state Y = (X, over) into this chute; ``over`` in user units."""
        value = float(Y[-1]) / self.scale
        self._set_over(value)
        self.base.set(Y[:-1])
        return value

    def _on(self, disc: Discretization, fit: bool) -> CurveSystems:
        """The systems of these parameters on the mesh ``disc``: plain, or (``fit``) with
        vertices on the yield surfaces of this chute's current state (ValueError if it has
        none, or two fewer than FIT_GAP[0] cells apart)."""
        chute = fitted(self.chute, disc, FIT_GAP[0]) if fit else \
            SteadyStates(self.chute.params, disc, closures=self.chute.closures)
        return CurveSystems(self.params, self.over, self.lower, self.upper, self.depth_range,
                            chute)

    def _carry(self, kind: str, Y: np.ndarray, other: CurveSystems, hold_depth: bool = False
               ) -> Point:
        """The point of ``other``'s ``kind`` curve at the ``over`` (or with ``hold_depth`` the
        h/d) of Y, a state of this mesh's ``kind`` curve: the state loaded into ``other``'s
        chute, a one-parameter branch point solved there as the seed, then Newton on the
        extended system."""
        value = self._load(Y)
        other._set_over(value)
        other.chute.model.load_state(self.chute.model)
        X = other.base.get()
        if kind == "depth_fold":     # the depth is at a turn there: hold the hold-up
            seed = other.branch_cont.solve_at(X, X[other.holdup_index], other.holdup_index)
        else:
            seed = other.branch_cont.solve_at(X, float(Y[-2]))
        if not hold_depth:
            return other._start(kind, seed, value)
        cont = other.curves_of[kind]
        cont.sys.reference = other.branch_cont.weight * seed.tangent / \
            other.branch_cont.norm(seed.tangent)
        depth = len(seed.X) - 1
        return cont.solve_at(np.concatenate([seed.X, [value * self.scale]]), float(Y[-2]),
                             depth)
