"""Steady states of a chute: cold start, solves at given hold-up or depth, branches.

This is where the physics model meets the generic solvers: it builds the bordered systems of
:mod:`granflow_fem.model` (hold-up H, depth A = h/d or a physical parameter at fixed depth or
hold-up as the parameter) and drives the continuation of :mod:`granflow_fem.continuation` from
a thin layer, so that no initial guess is ever needed from the user.  It also knows how a branch
ends physically: the dense-limit asymptote where the layer locks.
"""

from __future__ import annotations

import hashlib
import math
import os
import zipfile
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..core.errors import ConvergenceError, NoSteadyState
from ..core.parameters import CONTINUATION, REGISTRY, Parameters, StateValues, continuation
from ..discretize.model import ChuteModel, Discretization
from ..physics.closures import LUN_JOHNSON_JACKSON, ClosureSet
from ..solvers.bordered import BorderedSystem
from ..solvers.continuation import Continuation, Event, Point, StepControl, load_points, save_points
from .transient import Transient

THIN_HOLDUPS = (0.5, 0.1)  # hold-ups of the cold-start layer (up to about two diameters deep)
MAX_POINTS = 4000
LOCKED = 1e-7              # 1 - nu_mean/nu0 below this: the layer has locked (dense limit)
# the coarse walk of a cold start (SteadyStates._by_coarse_walk): its mesh, the least relative
# distance
# of the target from the folds on it, the least slope of the crossing and the largest relative
# difference of mdot* from the finer mesh's state
COARSE_CELLS = 16
# targets this close to the thin layer (h/d, H; it starts at H = 0.5, h/d about 1.7) are a few
# steps of the walk away: building and walking the coarse chute costs more (h/d 2: 0.46 s
# against 0.37 s for the walk, 200 cells)
THIN_TARGETS = {"depth": 3.0, "H": 1.0}
FOLD_MARGIN = 0.02
MIN_SLOPE = 0.05
MESH_ERROR = 2e-3
# the walk table's folder: $GRANFLOW_CACHE/walks, else the user's cache
WALKS = (Path(os.environ["GRANFLOW_CACHE"]) if os.environ.get("GRANFLOW_CACHE") else
         Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "granflow") / "walks"
# the package source: a walk is valid only for the code that took it
_SOURCE = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(
    Path(__file__).parents[1].rglob("*.py")))).hexdigest()


@dataclass
class Solution(StateValues):
    """A located steady state: its values and where it sits among the states found."""

    values: dict
    newton_iterations: int
    index: int
    candidates: list[dict]
    error_estimate: float | None = None     # relative, of mdot* (solve_to_tolerance)


@dataclass
class Traced:
    """The crossings of a target found on the depth branch from a thin layer (SteadyStates.solve).

    Attributes:
        crossings: the distinct states at the target, in the order the walk met them.
        path: the points of the walk from its first point to where it stopped.
        why: why the walk ended before its stop criterion (the branch ended, a step failed).
        release_at: the hold-up of the layer to release from rest if there is no crossing.
        search: the range (low, limit) of the hold-up or depth that ends the walk.
    """

    crossings: list[Point]
    path: list[Point]
    why: str | None
    release_at: float
    search: tuple[float, float]



def nearest(values: Sequence[float], target: float) -> int:
    """The index of the value nearest ``target`` (the first of equals).  A target beyond every
    value picks the largest or smallest: there |value - target| would round to |target| for
    all of them when |target| dwarfs the values, making them equally near."""
    v = np.asarray(values, dtype=float)
    if target >= v.max():
        return int(np.argmax(v))
    if target <= v.min():
        return int(np.argmin(v))
    return int(np.argmin(np.abs(v - target)))


class SteadyStates:
    """One chute configuration (parameters, discretization, closure set) and its steady
    states."""

    def __init__(self, params: Parameters, disc: Discretization = Discretization(),
                 yield_vertices: tuple[int, ...] = (),
                 closures: ClosureSet = LUN_JOHNSON_JACKSON) -> None:
        self.model = ChuteModel(params, disc, yield_vertices=yield_vertices, closures=closures)
        self._systems: dict[str, tuple[BorderedSystem, Continuation]] = {}

    @property
    def params(self) -> Parameters:
        """The parameters in use: those loaded in the model (a parameter branch loads those of
        its first point while it runs); setting them loads them."""
        return self.model.params

    @params.setter
    def params(self, params: Parameters) -> None:
        self.model.set_parameters(params)

    @property
    def closures(self) -> ClosureSet:
        """The closure set of the model."""
        return self.model.closures

    # --- systems --------------------------------------------------------------------------
    def system(self, parameter: str, hold: str = "depth") -> tuple[BorderedSystem, Continuation]:
        """The bordered system and its continuation in the model scalar ``parameter``.

        Args:
            parameter: the model scalar of a continuation quantity (CONTINUATION): "H",
                "depth" or a parameter's R-space scalar ("theta", "p_f", "Fr_star", ...; angles
                in radians there).
            hold: for a physical parameter, which of "depth" and "H" stays fixed.

        The unknown scalars are the model's algebraic scalars (the surface volume fraction nu_s,
        closed by nu(1) = nu_s, and with the inverse friction law the wall shear stress) and,
        unless the hold-up is the parameter or held, the hold-up H (closed by the depth).
        """
        if parameter in ("H", "depth"):
            hold = None
        elif parameter not in {c.scalar for c in CONTINUATION.values()}:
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
                                control=StepControl(ds=0.05, ds_max=3.0, drift=0.01,
                                                    contraction=0.5))
            self._systems[key] = (sys_, cont)
        return self._systems[key]

    def _evaluator(self, parameter: str) -> Callable[[], dict]:
        """model.evaluate() plus the parameter's value under its branch name, in user units."""
        m = self.model
        c = continuation(parameter)

        def evaluate() -> dict:
            H = m.scalar("H")
            if not (math.isfinite(H) and H > 0 and np.all(np.isfinite(m.w.x.array))):
                # a corrector that left the physical states (no layer, or a diverged state)
                raise ConvergenceError(f"no physical state (hold-up {H:.3g})")
            values = m.evaluate()
            values.setdefault(c.label, m.scalar(parameter) / c.scale(self.params))
            return values

        return evaluate

    # --- cold start -----------------------------------------------------------------------
    def column(self, sys_: BorderedSystem, scalar: str) -> int:
        """The index in X of a model scalar of ``sys_`` (its parameter: -1)."""
        target = self.model.scalars[scalar]
        if target is sys_.parameter:
            return -1
        return sys_.n + next(j for j, c in enumerate(sys_.columns) if c is target)

    def start(self, release_at: float | None = THIN_HOLDUPS[0]) -> tuple[Point, bool]:
        """A steady thin layer as a point of the depth branch, and whether it is one (False:
        the state a released layer settled in).

        Newton from uniform guesses at the hold-ups THIN_HOLDUPS; where none converges, a layer
        of hold-up ``release_at`` is released from rest (:meth:`Transient.release`) and its
        steady state, if it reaches one, is taken.  Raises NoSteadyState with what the released
        layer does otherwise (it arrests or accelerates without bound), or at once if
        ``release_at`` is None.
        """
        m = self.model
        sys_, cont = self.system("depth")
        col = self.column(sys_, "H")
        for H in THIN_HOLDUPS:
            for nu_guess, u_guess in ((0.3, 1.0), (0.2, 1.0), (0.4, 0.5), (0.05, 1.0)):
                m.set_scalar("nu_s", nu_guess)
                m.set_scalar("H", H)
                m.set_scalar("depth", H / nu_guess)
                f1 = self.closures.f1(nu_guess, m.nu0)
                m.set_state(lambda x: 0 * x + nu_guess, lambda x: 0 * x + u_guess,
                            lambda x: (H * (1 - x) + 0.2) / f1)
                try:
                    return cont.solve_at(sys_.get(), H, col), True
                except ConvergenceError:
                    pass
        if release_at is None:
            raise NoSteadyState("no steady thin layer")
        H = release_at
        steady, fate = Transient(self.model).release(H)
        if steady:
            m.set_scalar("depth", m.evaluate()["depth"])
            try:
                return cont.solve_at(sys_.get(), H, col), False
            except ConvergenceError as err:
                fate = f"it settles, but Newton from there fails ({err})"
        raise NoSteadyState(f"no steady thin layer, and a layer of hold-up {H:.4g} released "
                            f"from rest {fate}")

    def _walk(self, way: int, points: list[Point] | None = None) -> list[Point] | None:
        """The march of the depth branch from the thin layer (way +1: toward deeper layers,
        -1: shallower) that earlier solves of this chute took, read from the walk table, or
        (``points`` given) written there.  The table ($XDG_CACHE_HOME/granflow, one file per
        parameter set, mesh, way and package source) holds the accepted points with their
        tangents and next steps, so that a solve that reads it takes exactly the steps the
        march would take; an unreadable or unwritable table is a march.  The closure set's
        fingerprint is part of the key."""
        key = hashlib.sha256(repr((self.params, self.model.disc, way, _SOURCE,
                                   self.closures.fingerprint())).encode())
        path = WALKS / f"{key.hexdigest()[:32]}.npz"
        try:
            if points is None:
                return load_points(str(path)) if path.exists() else None
            path.parent.mkdir(parents=True, exist_ok=True)
            save_points(str(path), points)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None
        return points

    # --- branches -------------------------------------------------------------------------
    def trace(self, parameter: str, start: Point, stop: Callable[[Point], bool],
              direction: float = 1.0, max_points: int = MAX_POINTS, hold: str = "depth",
              ds: float | None = None, include_start: bool = True, events: bool = True
              ) -> Iterator[Point | Event]:
        """Points and events of the branch from ``start`` until ``stop`` or its physical end.

        The branch ends by itself where the layer locks (1 - nu_mean/nu0 < LOCKED: nu -> nu0,
        T* -> 0, mdot* -> 0, the collisional theory's dense limit) or where T* or mdot* vanish;
        a last Event of kind "asymptote" or "end" then says so (``message``; for an asymptote
        ``values`` holds the depth, hold-up and parameter extrapolated to mdot* = 0).
        ``ds`` and ``include_start`` resume a march, ``events=False`` skips folds and extrema
        (see Continuation.march).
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
                               ds=ds, include_start=include_start, events=events):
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
        label = continuation(parameter).label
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
              search_to: float | None = None, walk: bool = False) -> Solution:
        """The steady state at ``parameter`` = target ("depth", or "holdup": the scalar "H"),
        from a cold start.

        The depth branch is traced from a thin layer (:meth:`start`; or read, as far as an
        earlier solve of this chute traced it, from the walk table :meth:`_walk`, which gives
        the same points without their Newton solves) and the crossings of
        ``parameter`` = target are located on it (between two points, or on either side of a
        turn of the hold-up between them), then solved for exactly.  Without ``near_mdot`` the
        first crossing is returned (the state reached by thickening a thin layer); with it, the
        branch is traced on until ``parameter`` passes ``search_to`` (default 2 target + 5)
        and the distinct state whose mdot* is nearest is chosen.  Without a crossing, a layer
        of the target's size is released from rest (:meth:`Transient.release`): for a hold-up
        target the state it settles in is returned, else NoSteadyState says what the branch and
        the released layer do instead (the layer locks, or accelerates without bound).

        Unless ``walk`` is set, the walk table holds a walk of this chute or the target is
        next to the thin layer (THIN_TARGETS), the branch is first traced on a coarse mesh
        (:meth:`_by_coarse_walk`), whose crossings, solved again on this mesh by Newton, are
        returned where the coarse branch shows that they are the crossings the walk on this
        mesh finds; elsewhere this mesh's branch is traced.
        """
        parameter = {"holdup": "H"}.get(parameter, parameter)
        if parameter not in ("H", "depth"):
            raise ValueError(f"solve at a depth or hold-up, not {parameter!r}")
        if not (math.isfinite(target) and target > 0):
            raise ValueError(f"{parameter} = {target} must be positive")
        walks = {way: self._walk(way) for way in (1, -1)}     # walks of earlier runs
        if not (walk or walks[1] or walks[-1] or target <= THIN_TARGETS[parameter]) \
                and self.model.disc.cells >= 2 * COARSE_CELLS:
            found = self._by_coarse_walk(parameter, target, near_mdot, search_to)
            if found is not None:
                return found
        traced = self._trace_to(parameter, target, near_mdot, search_to, walks)
        sys_, cont = self.system("depth")
        crossings = traced.crossings
        if not crossings:        # what the physics does instead: a layer released from rest
            H = traced.release_at
            steady, fate = Transient(self.model).release(H)
            if steady and parameter == "H":   # a stable state off the thin-layer branch
                self.model.set_scalar("depth", self.model.evaluate()["depth"])
                crossings.append(cont.solve_at(sys_.get(), target, self.column(sys_, parameter)))
            else:
                raise NoSteadyState(f"no steady state at {continuation(parameter).label} = "
                                    f"{target:g}: " + self._fate(traced.path[-1], traced.why)
                                    + f"; a layer of hold-up {H:.4g} released from rest {fate}")
        return self._chosen(crossings, near_mdot)

    def _chosen(self, crossings: list[Point], near_mdot: float | None) -> Solution:
        """The first crossing, or the one whose mdot* is nearest ``near_mdot``, set as the
        model's state."""
        pick = 0 if near_mdot is None else nearest([c.values["mdot"] for c in crossings],
                                                   near_mdot)
        chosen = crossings[pick]
        self.system("depth")[0].set(chosen.X)
        return Solution(self.model.evaluate(), chosen.newton_its, pick,
                        [c.values for c in crossings])

    def _trace_to(self, parameter: str, target: float, near_mdot: float | None,
                  search_to: float | None, walks: dict[int, list[Point] | None],
                  release: bool = True) -> Traced:
        """The crossings of ``parameter`` = target on the depth branch from a thin layer, found
        as :meth:`solve` describes (``walks``: the walk table's walks of this chute, by way;
        ``release=False``: NoSteadyState where no thin layer is steady, no released layer)."""
        sys_, cont = self.system("depth")
        col = self.column(sys_, parameter)
        # where no thin layer flows steadily, a layer of about the target size is released
        release_at = target if parameter == "H" else target * self.model.nu0
        known = walks[1] or walks[-1]
        if known:
            start, thin = known[0], True
            if not walks[1]:                                     # orient to depth increasing
                start = Point(start.X, -start.tangent, start.arclength, start.newton_its, start.values)
        else:
            start, thin = self.start(release_at if release else None)
        limit = max(search_to if search_to is not None else 2.0 * target + 5.0,
                    2.0 * start.X[col])
        low = 0.5 * min(target, start.X[col])

        def f(p: Point) -> float:
            return float(p.X[col] - target)

        def rate(p: Point) -> float:
            return float(p.tangent[col])

        crossings: list[Point] = []

        def add(a: Point, b: Point) -> None:
            located = cont.locate(a, b, f, f(a), f(b), ftol=1e-12 * target)
            p = cont.solve_at(located.X, target, col)            # exactly at the target
            p.newton_its += located.newton_its                   # its to locate the state
            if all(cont.norm(p.X - c.X) > 1e-7 * (1.0 + cont.norm(c.X)) for c in crossings):
                crossings.append(p)

        if f(start) == 0.0:
            crossings.append(start)

        def stop(p: Point) -> bool:
            return (near_mdot is None and bool(crossings)) or not low <= p.X[col] <= limit

        way = -1 if f(start) * rate(start) > 0 else 1     # the way the quantity nears target
        if way < 0:
            start = Point(start.X, -start.tangent, start.arclength, start.newton_its, start.values)
        walked = walks[way] or [start]

        def points() -> Iterator[Point | Event]:
            yield from walked[1:]
            last = walked[-1]
            for item in self.trace("depth", last, stop, events=False, include_start=False,
                                   ds=last.step):
                if isinstance(item, Point):
                    walked.append(item)
                yield item

        path = [start]
        why = None
        try:
            for item in points():
                if isinstance(item, Event):
                    why = item.message
                    continue
                prev = path[-1]
                if f(prev) * f(item) < 0 or f(item) == 0.0:
                    add(prev, item)
                elif rate(prev) * rate(item) < 0 and min(abs(f(prev)), abs(f(item))) < \
                        2.0 * (item.arclength - prev.arclength):      # it turns near the target (|rate| <= 1):
                    turn = cont.locate(prev, item, rate, rate(prev), rate(item))   # may cross twice
                    if f(turn) * f(item) < 0:
                        add(prev, turn)
                        add(turn, item)
                path.append(item)
                if stop(item):
                    break
        except ConvergenceError as err:
            why = str(err)
        if thin and len(walked) > len(walks[way] or ()):
            self._walk(way, walked)
        return Traced(crossings, path, why, release_at, (low, limit))

    def _by_coarse_walk(self, parameter: str, target: float, near_mdot: float | None,
                        search_to: float | None) -> Solution | None:
        """The state :meth:`solve` returns, from the walk of a coarse mesh (COARSE_CELLS cells
        of the same elements and grading) and one Newton solve on this mesh per crossing
        found there; None where the coarse walk cannot show that its crossings are those of
        this mesh's walk.

        The walk finds a crossing where q - target changes sign between two points (q: the
        hold-up or depth), so the walks of two meshes whose branches differ by less than the
        distance of the target from every turn of q (a fold) find the same crossings in the
        same order; the same holds for the range [low, limit] that ends a search of several
        crossings, and for the first point, which sets the way the walk goes.  The coarse walk
        is accepted when these distances exceed FOLD_MARGIN (relative) on it, when q crosses
        the target at a slope |dq/ds| of at least MIN_SLOPE there (no near-fold a finer mesh
        could turn into one), when it ends by its own criterion, and when each crossing
        solved on this mesh is distinct and has mdot* within MESH_ERROR (relative) of its
        coarse state: the branches of COARSE_CELLS and of 200 P2 cells differ by 1e-3 of
        the fold depths (6.8525 and 4.1853 against 6.8560 and 4.1844 at Fig 7a) and 5e-4 of
        mdot* (at Table 3).
        """
        coarse = SteadyStates(self.params, replace(self.model.disc, cells=COARSE_CELLS),
                       closures=self.closures)
        try:
            traced = coarse._trace_to(parameter, target, near_mdot, search_to,
                                      {way: coarse._walk(way) for way in (1, -1)},
                                      release=False)
        except (NoSteadyState, ConvergenceError):
            return None
        if not (traced.crossings and traced.why is None
                and coarse._clear_of_folds(traced, parameter, target)):
            return None
        sys_c, _ = coarse.system("depth")
        sys_, cont = self.system("depth")
        col = self.column(sys_, parameter)
        crossings: list[Point] = []
        for c in traced.crossings:
            sys_c.set(c.X)
            self.model.load_state(coarse.model)
            self.model.set_scalar("depth", coarse.model.scalar("depth"))
            try:
                p = cont.solve_at(sys_.get(), target, col)
            except ConvergenceError:
                return None
            if abs(p.values["mdot"] - c.values["mdot"]) > MESH_ERROR * abs(c.values["mdot"]) \
                    or any(cont.norm(p.X - o.X) <= 1e-7 * (1.0 + cont.norm(o.X))
                           for o in crossings):
                return None
            crossings.append(p)
        return self._chosen(crossings, near_mdot)

    def _clear_of_folds(self, traced: Traced, parameter: str, target: float) -> bool:
        """Whether the target, and the ends of the search range, are more than FOLD_MARGIN
        (relative) from the first point and from every turn of q (the hold-up or depth) on
        the walk, and q crosses the target at a slope of at least MIN_SLOPE.  A turn lies
        between two points a, b; as |dq/ds| <= 1 (the tangent has unit weighted norm, q is a
        scalar of weight 1), its q is within (q_a + q_b -+ l)/2 for an arc of length l
        between them, taken as twice their distance."""
        sys_, cont = self.system("depth")
        col = self.column(sys_, parameter)
        levels = [target, *traced.search]
        path = traced.path
        spans = [(path[0].X[col], path[0].X[col])]
        for a, b in zip(path, path[1:]):
            if a.tangent[col] * b.tangent[col] < 0:
                half = cont.norm(b.X - a.X)
                mid = 0.5 * (a.X[col] + b.X[col])
                spans.append((mid - half, mid + half))
        clear = all(not lo - FOLD_MARGIN * q <= q <= hi + FOLD_MARGIN * q
                    for q in levels for lo, hi in spans)
        return clear and all(abs(c.tangent[col]) >= MIN_SLOPE for c in traced.crossings)

    def _fate(self, last: Point, why: str | None) -> str:
        """What the branch from a thin layer does where it ends without the target state
        (``last``: its last point)."""
        v = last.values
        where = (f"the branch from a thin layer ends at h/d {v['depth']:.4g}, hold-up "
                 f"{v['holdup']:.4g}, mdot* {v['mdot']:.3g}")
        return where + (f" ({why})" if why else "")

    def branch(self, lower: float, upper: float, max_points: int = MAX_POINTS, *,
               parameter: str = "depth", hold: str | None = None, at: float | None = None,
               resume: Point | None = None) -> Iterator[Point | Event]:
        """The steady branch in ``parameter`` from ``lower`` until it leaves [lower, upper].

        Args:
            lower, upper: the bounds, in the units of the branch name (the parameter's field:
                cgs, angles in degrees); lower is the first point, and upper < lower traces
                downward.
            parameter: a label of CONTINUATION ("depth", "holdup", "theta", "pf", "Fr", ...),
                a model scalar ("H", "p_f", "Fr_star") or a Parameters field ("p_f").
            hold, at: for a physical parameter, "depth" or "H" and the value it is held at.
            resume: a point of an earlier run of this branch with its ``step`` (a checkpoint):
                the march continues after it as that run would have.

        A depth or hold-up branch starts from a thin layer and moves to ``lower``; a parameter
        branch starts from the state :meth:`solve` finds at hold = at for the parameters with
        this one at ``lower`` (the first state met from a thin layer), which are the
        parameters in use (:attr:`params`) while it runs.  Yields points (in branch order)
        and located folds/extrema as they are found, and last an "asymptote"/"end" Event if
        the branch ends before leaving the range.  Each point's values include the parameter
        under its branch name.  Invalid arguments raise ValueError at the call, before
        anything is computed.
        """
        c = continuation(parameter)
        if not (math.isfinite(lower) and math.isfinite(upper) and lower != upper):
            raise ValueError(f"need finite from != to, got from = {lower}, to = {upper}")
        if c.field is None:
            if hold is not None or at is not None:
                raise ValueError(f"a {c.label} branch holds neither depth nor hold-up fixed")
            if not (lower > 0 and upper > 0):
                raise ValueError(f"need 0 < from, to for {c.label}, got from = {lower}, "
                                 f"to = {upper}")
        else:
            if hold not in ("depth", "H") or at is None or not (math.isfinite(at) and at > 0):
                raise ValueError(f"a {c.label} branch needs a positive fixed depth or hold-up")
            for bound in (lower, upper):           # validated by the parameter set's own checks
                c.at(self.params, bound)
        return self._branch(c.label, lower, upper, max_points, hold, at, resume)

    def _branch(self, label: str, lower: float, upper: float, max_points: int, hold: str | None,
                at: float | None, resume: Point | None) -> Iterator[Point | Event]:
        c = CONTINUATION[label]
        scale = c.scale(self.params)
        sys_, cont = self.system(c.scalar, hold or "depth")
        given = self.params
        try:
            if c.field is not None:
                self.params = c.at(given, lower)
            if resume is not None:
                if hold is not None:
                    self.model.set_scalar(hold, at)
                point, ds = resume, resume.step
            else:
                try:
                    self.solve(c.scalar if hold is None else hold, lower if hold is None else at)
                except NoSteadyState as err:
                    if c.field is None:                    # solve names the depth or hold-up
                        raise
                    unit = " deg" if REGISTRY[c.field].unit == "deg" else ""
                    raise NoSteadyState(f"no first point of the {label} branch at {label} = "
                                        f"{lower:g}{unit}: {err}") from err
                point, ds = cont.solve_at(sys_.get(), lower * scale), None
            lo, hi = sorted((lower * scale, upper * scale))
            if resume is not None and not lo <= point.X[-1] <= hi:
                return                     # the march it resumes had left the range: done
            yield from self.trace(c.scalar, point, lambda p: not (lo <= p.X[-1] <= hi),
                                  direction=1.0 if upper > lower or resume is not None else -1.0,
                                  max_points=max_points, hold=hold or "depth", ds=ds,
                                  include_start=resume is None)
        finally:
            self.params = given
