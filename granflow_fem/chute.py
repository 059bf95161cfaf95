"""Steady states of a chute: cold start, solves at given hold-up or depth, branches.

This is where the physics model meets the generic solvers: it builds the bordered systems of
:mod:`granflow_fem.model` (hold-up H, depth A = h/d or a physical parameter at fixed depth or
hold-up as the parameter) and drives the continuation of :mod:`granflow_fem.continuation` from
a thin layer, so that no initial guess is ever needed from the user.  It also knows how a branch
ends physically: the dense-limit asymptote where the layer locks.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from . import closures as cl
from .continuation import Continuation, Event, Point, StepControl
from .model import ChuteModel, Discretization
from .params import Parameters
from .solver import BorderedSystem, ConvergenceError

THIN_HOLDUP = 0.5          # hold-up of the cold-start layer (about two particle diameters deep)
MAX_POINTS = 4000
LOCKED = 1e-7              # 1 - nu_mean/nu0 below this: the layer has locked (dense limit)
DEG = math.pi / 180.0

# continuation parameters: branch name (CLI, CSV, JSON) -> (model scalar, model units per unit)
PARAMETERS = {
    "depth": ("depth", 1.0), "holdup": ("H", 1.0),
    "theta": ("theta", DEG), "pf": ("p_f", 1.0), "e": ("e", 1.0), "e_w": ("e_w", 1.0),
    "specularity": ("specularity", 1.0), "phi": ("phi", DEG), "delta": ("delta", DEG),
}


def branch_name(scalar: str) -> str:
    """The branch name of a model scalar ("H" -> "holdup", "p_f" -> "pf"); itself if none."""
    return next((k for k, (name, _) in PARAMETERS.items() if name == scalar), scalar)


class NoSteadyState(RuntimeError):
    """No steady state was found; the message says what the branch did instead."""


@dataclass
class Solution:
    """A located steady state: its values and where it sits among the states found."""

    values: dict
    newton_iterations: int
    index: int
    candidates: list[dict]


class Chute:
    """One chute configuration (parameters + discretization) and its steady states."""

    def __init__(self, params: Parameters, disc: Discretization = Discretization()) -> None:
        self.model = ChuteModel(params, disc)
        self.params = params
        self._systems: dict[str, tuple[BorderedSystem, Continuation]] = {}

    # --- systems --------------------------------------------------------------------------
    def system(self, parameter: str, hold: str = "depth") -> tuple[BorderedSystem, Continuation]:
        """The bordered system and its continuation in the model scalar ``parameter``.

        Args:
            parameter: "H", "depth" or a physical parameter held in an R-space scalar of the
                model ("theta", "p_f", "e", "e_w", "specularity", "phi", "delta", ...; angles in
                radians there).
            hold: for a physical parameter, which of "depth" and "H" stays fixed.

        The unknown scalars are the model's algebraic scalars (the surface volume fraction nu_s,
        closed by nu(1) = nu_s, and with the inverse friction law the wall shear stress) and,
        unless the hold-up is the parameter or held, the hold-up H (closed by the depth).
        """
        if parameter in ("H", "depth"):
            hold = None
        elif parameter not in self.model.scalars or parameter == "nu_s":
            raise ValueError(f"unknown continuation parameter {parameter!r}")
        elif hold not in ("depth", "H"):
            raise ValueError(f"hold must be 'depth' or 'H', got {hold!r}")
        key = (parameter, hold)
        if key not in self._systems:
            m, S = self.model, self.model.scalars
            free_H = "H" not in (parameter, hold)
            unknowns = [S[name] for name, _ in m.closure] + ([S["H"]] if free_H else [])
            constraints = [m.constraints[name] for _, name in m.closure] \
                + ([m.constraints["depth"]] if free_H else [])
            sys_ = BorderedSystem(m.F_steady, m.w, unknowns, constraints, parameter=S[parameter],
                                  pivoting=m.pivoting,
                                  prefix=f"granflow_{parameter}_{hold or 'free'}_"
                                         f"{m.fixed['friction'][:3]}_")
            funcs = {"mdot": sys_.gradient(m.functionals["mdot"])}
            if not free_H:
                funcs["depth"] = sys_.gradient(m.functionals["depth"])
            cont = Continuation(sys_, funcs, evaluate=self._evaluator(parameter),
                                control=StepControl(ds=0.05, ds_max=1.0))
            self._systems[key] = (sys_, cont)
        return self._systems[key]

    def _evaluator(self, parameter: str) -> Callable[[], dict]:
        """model.evaluate() plus the parameter's value under its branch name, in user units."""
        m = self.model
        label = branch_name(parameter)
        scale = PARAMETERS.get(label, (parameter, 1.0))[1]

        def evaluate() -> dict:
            values = m.evaluate()
            values.setdefault(label, m.scalar(parameter) / scale)
            return values

        return evaluate

    # --- cold start -----------------------------------------------------------------------
    def thin_layer(self) -> None:
        """A steady thin layer (H = THIN_HOLDUP) by Newton from a uniform guess."""
        m, H = self.model, THIN_HOLDUP
        sys_, cont = self.system("H")
        m.set_scalar("H", H)
        last = None
        for nu_guess, u_guess in ((0.3, 1.0), (0.2, 1.0), (0.4, 0.5)):
            m.set_scalar("nu_s", nu_guess)
            f1 = cl.f1(nu_guess, m.nu0)
            m.set_state(lambda x: 0 * x + nu_guess, lambda x: 0 * x + u_guess,
                        lambda x: (H * (1 - x) + 0.2) / f1)
            try:
                cont.solve_at(sys_.get(), H)
                return
            except ConvergenceError as err:
                last = err
        raise ConvergenceError(f"no steady flowing thin layer (H = {H}) to start from ({last}); "
                               "at these parameters the layer may not flow steadily at all: "
                               "`granflow transient --from rest` shows what it does")

    def start(self, parameter: str) -> Point:
        """The thin-layer steady state as a point of the branch in ``parameter``."""
        self.thin_layer()
        m = self.model
        m.set_scalar("depth", m.evaluate()["depth"])
        sys_, cont = self.system(parameter)
        return cont.solve_at(sys_.get(), m.scalar(parameter))

    # --- branches -------------------------------------------------------------------------
    def trace(self, parameter: str, start: Point, stop: Callable[[Point], bool],
              direction: float = 1.0, max_points: int = MAX_POINTS, hold: str = "depth",
              ds: float | None = None, include_start: bool = True) -> Iterator[Point | Event]:
        """Points and events of the branch from ``start`` until ``stop`` or its physical end.

        The branch ends by itself where the layer locks (1 - nu_mean/nu0 < LOCKED: nu -> nu0,
        T* -> 0, mdot* -> 0, the collisional theory's dense limit) or where T* or mdot* vanish;
        a last Event of kind "asymptote" or "end" then says so (``message``; for an asymptote
        ``values`` holds the depth, hold-up and parameter extrapolated to mdot* = 0).
        ``ds`` and ``include_start`` resume a march (see Continuation.march).
        """
        _, cont = self.system(parameter, hold)
        recent: deque[Point] = deque(maxlen=3)
        ended: list[str] = []

        def stop_or_end(p: Point) -> bool:
            if stop(p):
                return True
            kind = self._end(p)
            if kind:
                ended.append(kind)
            return bool(kind)

        for item in cont.march(start, stop_or_end, max_points=max_points, direction=direction,
                               ds=ds, include_start=include_start):
            if isinstance(item, Point):
                recent.append(item)
            yield item
        if ended:
            yield self._end_event(ended[0], parameter, list(recent))

    def _end(self, p: Point) -> str | None:
        """"asymptote" if the layer has locked, "end" if T* or mdot* vanished, else None."""
        v = p.values
        if 1.0 - v["nu_mean"] / self.model.nu0 < LOCKED:
            return "asymptote"
        if v["T_base"] < 1e-12 or v["mdot"] < 1e-10:
            return "end"
        return None

    def _end_event(self, kind: str, parameter: str, recent: list[Point]) -> Event:
        last = recent[-1]
        label = branch_name(parameter)
        where = {"depth": "h/d", "holdup": "H"}.get(label, label)
        if kind == "end":
            what = "T* at the plane" if last.values["T_base"] < 1e-12 else "mdot*"
            return Event("end", label, last, f"{what} -> 0 at {where} = "
                         f"{last.values[label]:.6g}: the branch ends")
        # quadratic in mdot* through the last points, evaluated at mdot* = 0
        m = np.array([p.values["mdot"] for p in recent])
        values = {"mdot": 0.0}
        for key in dict.fromkeys([label, "depth", "holdup"]):
            y = np.array([p.values[key] for p in recent])
            values[key] = float(np.polyval(np.polyfit(m, y, len(m) - 1), 0.0)) \
                if len(m) > 1 and np.ptp(m) > 0 else float(y[-1])
        return Event("asymptote", label, last,
                     f"mdot* -> 0 at {where} = {values[label]:.6g} (nu -> nu0, T* -> 0): "
                     "vertical asymptote", values)

    def solve(self, parameter: str, target: float, near_mdot: float | None = None,
              search_to: float | None = None) -> Solution:
        """The steady state at ``parameter`` = target ("H" or "depth"), from a cold start.

        The branch is traced from a thin layer.  Without ``near_mdot`` the first state met is
        returned (the one reached by thickening a thin layer); with it, the branch is traced on
        to ``search_to`` (default 2 target + 5) and the state whose mdot* is nearest is chosen.
        """
        if not (math.isfinite(target) and target > 0):
            raise ValueError(f"{parameter} = {target} must be positive")
        sys_, cont = self.system(parameter)
        start = self.start(parameter)
        direction = 1.0 if target >= start.X[-1] else -1.0
        limit = search_to if search_to is not None else 2.0 * target + 5.0
        crossings: list[Point] = []
        prev = start
        if abs(start.X[-1] - target) < 1e-12 * target:
            crossings.append(start)

        def stop(p: Point) -> bool:
            if near_mdot is None and crossings:
                return True
            return p.X[-1] > limit or p.X[-1] < min(target, start.X[-1]) * 0.5

        try:
            for item in self.trace(parameter, start, stop, direction):
                if isinstance(item, Event):
                    continue
                if item is not start and (prev.X[-1] - target) * (item.X[-1] - target) <= 0:
                    crossings.append(cont.solve_at(prev.X, target))
                prev = item
        except ConvergenceError as err:
            if not crossings:
                raise NoSteadyState(f"no steady state at {parameter} = {target:g}: {err}") from err
        if not crossings:
            v = prev.values
            raise NoSteadyState(
                f"no steady state at {parameter} = {target:g}: the branch from a thin layer ends "
                f"at depth {v['depth']:.4g}, holdup {v['holdup']:.4g}, mdot* {v['mdot']:.3g}")
        pick = 0 if near_mdot is None else int(np.argmin(
            [abs(c.values["mdot"] - near_mdot) for c in crossings]))
        chosen = crossings[pick]
        sys_.set(chosen.X)
        return Solution(self.model.evaluate(), chosen.newton_its, pick,
                        [c.values for c in crossings])

    def branch(self, lower: float, upper: float, max_points: int = MAX_POINTS, *,
               parameter: str = "depth", hold: str | None = None, at: float | None = None,
               resume: Point | None = None) -> Iterator[Point | Event]:
        """The steady branch in ``parameter`` from ``lower`` until it leaves [lower, upper].

        Args:
            lower, upper: the bounds, in the units of the branch name (angles in degrees);
                lower is the first point, and upper < lower traces downward.
            parameter: a name of PARAMETERS ("depth", "holdup", "theta", "pf", "e", "e_w",
                "specularity", "phi", "delta") or of a model scalar ("H", "p_f").
            hold, at: for a physical parameter, "depth" or "H" and the value it is held at.
            resume: a point of an earlier run of this branch with its ``step`` (a checkpoint):
                the march continues after it as that run would have.

        A depth or hold-up branch starts from a thin layer and moves to ``lower``; a parameter
        branch solves at hold = at with the parameter at ``lower`` (the first state met from a
        thin layer).  Yields points (in branch order) and located folds/extrema as they are
        found, and last an "asymptote"/"end" Event if the branch ends before leaving the range.
        Each point's values include the parameter under its branch name.  Invalid arguments
        raise ValueError at the call, before anything is computed.
        """
        label = parameter if parameter in PARAMETERS else branch_name(parameter)
        if label not in PARAMETERS:
            raise ValueError(f"unknown continuation parameter {parameter!r}; one of "
                             f"{sorted(PARAMETERS)}")
        name = PARAMETERS[label][0]
        if not (math.isfinite(lower) and math.isfinite(upper) and lower != upper):
            raise ValueError(f"need finite from != to, got from = {lower}, to = {upper}")
        if name in ("depth", "H"):
            if hold is not None or at is not None:
                raise ValueError(f"a {label} branch holds neither depth nor hold-up fixed")
            if not (lower > 0 and upper > 0):
                raise ValueError(f"need 0 < from, to for {label}, got from = {lower}, to = {upper}")
        else:
            if hold not in ("depth", "H") or at is None or not (math.isfinite(at) and at > 0):
                raise ValueError(f"a {label} branch needs a positive fixed depth or hold-up")
            for bound in (lower, upper):           # validated by the parameter set's own checks
                self.params.replace(**{name: bound})
        return self._branch(label, lower, upper, max_points, hold, at, resume)

    def _branch(self, label: str, lower: float, upper: float, max_points: int, hold: str | None,
                at: float | None, resume: Point | None) -> Iterator[Point | Event]:
        name, scale = PARAMETERS[label]
        sys_, cont = self.system(name, hold or "depth")
        try:
            if name not in ("depth", "H"):
                self.model.set_parameters(self.params.replace(**{name: lower}))
            if resume is not None:
                if hold is not None:
                    self.model.set_scalar(hold, at)
                point, ds = resume, resume.step
            else:
                self.solve(name if hold is None else hold, lower if hold is None else at)
                point, ds = cont.solve_at(sys_.get(), lower * scale), None
            lo, hi = sorted((lower * scale, upper * scale))
            yield from self.trace(name, point, lambda p: not (lo <= p.X[-1] <= hi),
                                  direction=1.0 if upper > lower or resume is not None else -1.0,
                                  max_points=max_points, hold=hold or "depth", ds=ds,
                                  include_start=resume is None)
        finally:
            self.model.set_parameters(self.params)
