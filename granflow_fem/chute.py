"""Steady states of a chute: cold start, solves at given hold-up or depth, branches.

This is where the physics model meets the generic solvers: it builds the bordered systems of
:mod:`granflow_fem.model` (hold-up H or depth A = h/d as the parameter) and drives the
continuation of :mod:`granflow_fem.continuation` from a thin layer, so that no initial guess is
ever needed from the user.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import ufl

from dolfinx import fem

from . import closures as cl
from .continuation import Continuation, Event, Point, StepControl
from .model import ChuteModel, Discretization
from .params import Parameters
from .solver import BorderedSystem, ConvergenceError

THIN_HOLDUP = 0.5          # hold-up of the cold-start layer (about two particle diameters deep)
MAX_POINTS = 4000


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
    def system(self, parameter: str) -> tuple[BorderedSystem, Continuation]:
        """The bordered system and its continuation with "H" or "depth" as the parameter."""
        if parameter not in self._systems:
            m, S = self.model, self.model.scalars
            if parameter == "H":
                unknowns, constraints = [S["nu_s"]], [m.constraints["nu_s"]]
            elif parameter == "depth":
                unknowns = [S["nu_s"], S["H"]]
                constraints = [m.constraints["nu_s"], m.constraints["depth"]]
            else:
                raise ValueError(f"unknown continuation parameter {parameter!r}")
            sys_ = BorderedSystem(m.F_steady, m.w, unknowns, constraints, parameter=S[parameter],
                                  prefix=f"granflow_{parameter}_")
            funcs = {"mdot": self._gradient(sys_, m.functionals["mdot"])}
            if parameter == "H":
                funcs["depth"] = self._gradient(sys_, m.functionals["depth"])
            cont = Continuation(sys_, funcs, evaluate=m.evaluate,
                                control=StepControl(ds=0.05, ds_max=1.0))
            self._systems[parameter] = (sys_, cont)
        return self._systems[parameter]

    def _gradient(self, sys_: BorderedSystem, functional: ufl.Form) -> Callable[[], np.ndarray]:
        """d functional / dX of a UFL functional at the current state, in the layout of sys_."""
        m = self.model
        dw = fem.form(ufl.derivative(functional, m.w, ufl.TestFunction(m.V)))
        ds = [fem.form(ufl.derivative(functional, s, ufl.as_ufl(1.0))) for s in sys_.columns]

        def gradient() -> np.ndarray:
            g = np.zeros(sys_.m)
            fem.assemble_vector(g[: sys_.n], dw)
            g[sys_.n:] = [fem.assemble_scalar(f) for f in ds]
            return g

        return gradient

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
        raise ConvergenceError(f"cold start failed: {last}")

    def start(self, parameter: str) -> Point:
        """The thin-layer steady state as a point of the branch in ``parameter``."""
        self.thin_layer()
        m = self.model
        m.set_scalar("depth", m.evaluate()["depth"])
        sys_, cont = self.system(parameter)
        return cont.solve_at(sys_.get(), m.scalar(parameter))

    # --- branches -------------------------------------------------------------------------
    def trace(self, parameter: str, start: Point, stop: Callable[[Point], bool],
              direction: float = 1.0, max_points: int = MAX_POINTS) -> Iterator[Point | Event]:
        """Points and events of the branch from ``start`` until ``stop`` (or a dead end)."""
        _, cont = self.system(parameter)

        def stop_or_dead(p: Point) -> bool:
            v = p.values
            return stop(p) or v["T_base"] < 1e-12 or v["mdot"] < 1e-10
        yield from cont.march(start, stop_or_dead, max_points=max_points, direction=direction)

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

    def branch(self, lower: float, upper: float, max_points: int = MAX_POINTS
               ) -> Iterator[Point | Event]:
        """The steady branch in depth from h/d = lower until it leaves [lower, upper].

        Starts from a thin layer, moves to h/d = lower, then continues upward through every fold;
        yields points (in branch order) and located folds/extrema as they are found.
        """
        if not (0 < lower < upper):
            raise ValueError(f"need 0 < from < to, got from = {lower}, to = {upper}")
        _, cont = self.system("depth")
        point = self.start("depth")
        if point.X[-1] > lower:
            for item in self.trace("depth", point, lambda p: p.X[-1] < lower, direction=-1.0):
                if isinstance(item, Point):
                    point = item
        point = cont.solve_at(point.X, lower)
        yield from self.trace("depth", point, lambda p: not (lower <= p.X[-1] <= upper),
                              max_points=max_points)
