"""Regime atlas: the fold and extremum curves of the mdot*-h/d branch in two parameters.

Along the steady branch at one inclination (the mdot*-h/d curve of Fig 7a, parameter A = h/d)
three kinds of codimension-one points matter (docs/model.md §5c):

    depth_fold        dA/ds = 0     folds in h/d: three steady states at one depth between a pair
    mdot_extremum     dmdot*/ds = 0 a fed chute (flow-rate control) changes stability there
    holdup_extremum   dH/ds = 0     a closed chute (H fixed) changes stability there

Each is the zero set of g = grad(phi) . t (phi = A, mdot*, H; t the kernel direction of the
Jacobian) on the branch, so with a second parameter mu (theta or any other of PARAMETERS) promoted
to an unknown, [R = 0; g = 0] is a curve in (state, A, mu), continued by pseudo-arclength
(:class:`granflow_fem.continuation.ExtendedSystem`).  Where a curve turns back in mu two points
of its kind merge: a cusp, where the S-shape (or the pair of extrema) is born.  A curve ends where
mu leaves the range, the state leaves reach (h/d outside the depth window), the layer locks or
stops (nu -> nu0, mdot* -> 0, T* -> 0), it closes on itself, or the continuation stalls (a
singular point of the branch, e.g. where a piece of the solution set pinches off, or a run of
corners); the end says which.  A corner, where a constitutive threshold crossed at a quadrature
point turns the tangent abruptly, is passed from the tangent just beyond it.

Discovery: one-parameter branches from a thin layer at ``seeds`` values of mu across the range
give the folds and extrema there (seeds); each seed not already on a traced curve of its kind is
continued both ways.  A piece of the solution set that has split off the thin-layer branch is
reached by continuing its curves from a mu where it was still connected.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.parameters import Parameters


def _load_solvers() -> None:
    """Import the solver stack on first use: ``granflow`` builds its parser, which holds the
    atlas options, before it decides on which communicator PETSc starts (importing petsc4py's
    PETSc starts it), so this module imports nothing of it at load time."""
    global Chute, LOCKED, PARAMETERS, CurveContinuation, Event, ExtendedSystem, Point
    global StepControl, Discretization, ConvergenceError
    from .steady import LOCKED, PARAMETERS, Chute
    from ..solvers.continuation import Event, Point, StepControl
    from ..solvers.extended import CurveContinuation, ExtendedSystem
    from ..discretize.model import Discretization
    from ..core.errors import ConvergenceError

KINDS = ("depth_fold", "mdot_extremum", "holdup_extremum")
OVER = ("theta", "pf", "e", "e_w", "specularity", "phi", "delta")
MAX_CURVE_POINTS = 600
SEED_SHIFTS = np.array([0.0, 1e-3, -1e-3])   # tries of a seed branch, in units of the range
CREEP = (40, 0.1)         # a curve whose last 40 steps add up to less than 0.1 has stalled
VERIFY = (2e-3, 0.6)      # a cusp is checked on branches at over -+ 2e-3 within h/d +- 0.6
VERIFY_FINE = (0.1, 3.0)  # ... in steps of 0.1 pair width out to 3 pair widths of the cusp
VERIFY_CLOSING = 4.0      # the pair's gap must shrink at least 4 times from delta to delta/4
CORNER = (1e-4, 1e-3, 0.99)  # probe, step across, |cos| of the tangents' angle at a corner
MAX_CORNERS = 10          # corners passed per direction of a curve
QUANTITY = {"depth_fold": "depth", "mdot_extremum": "mdot", "holdup_extremum": "holdup"}
PAIR = (1e-5, 1e-2, (1e-11, 1e-10, 1e-9), 40)  # the pairs a cusp is located from: at 1e-5
    # relative in over from it (and a quarter of that), its curvature from a probe step of
    # 1e-2, solved to the first of these tolerances reached in 40 Newton steps (the extended
    # Newton's floor grows with the mesh: at the flat cusp of docs/atlas.md 1e-11 is reached on
    # 800 cells, corrections stall near 1e-8 on 1600 and 3200; its h/d moves by 6e-8 relative)
FIT_GAP = (4, 6)          # fitted meshes keep yield surfaces 4 cells apart; the plain mesh is
                          # fitted where they are 6 apart (hysteresis against refit cycles)
REFIT_PAUSE = 10          # points on the plain mesh before fitting is tried again after a failure
MEET = 5e-4               # a curve runs into another where their states agree to this (the
                          # same curve on two fitted meshes: within 1.6e-4; the two sides of a
                          # cusp one step from it: 1.2e-3 apart)
CHECK = (1e-4, 12)        # a cusp is found again on another mesh from the curve's point at least
                          # 1e-4 of the range away, within 12 curve steps either way


def _finite(p: Point) -> Point:
    """``p``, or ConvergenceError if its state or tangent is not finite (a failed linear solve
    of the one-parameter continuation, e.g. a zero pivot at a located fold, leaves inf in the
    tangent: seeds and checks must not use it)."""
    if not (np.all(np.isfinite(p.X)) and np.all(np.isfinite(p.tangent))):
        raise ConvergenceError(f"non-finite branch tangent at h/d = {p.X[-1]:.6g} (a failed "
                               f"linear solve)")
    return p


def _values(p: Point) -> dict:
    """The depth, mdot* and hold-up of a point."""
    return {k: float(p.values[k]) for k in ("depth", "mdot", "holdup")}


@dataclass
class Curve:
    """One continued curve: its points (values with the parameter under its name), the cusps
    on it and its two ends (each with ``reason``); ``states`` the unknowns Y and the kernel
    reference of each point (to solve on the curve again) in the systems of its ``owners``
    entry, the atlas that traced it (the atlas itself or a copy on a fitted mesh)."""

    kind: str
    points: list[dict] = field(default_factory=list)
    cusps: list[dict] = field(default_factory=list)
    ends: list[dict] = field(default_factory=list)
    states: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)
    corners: list[dict] = field(default_factory=list)
    owners: list["Atlas"] = field(default_factory=list, repr=False)


class Atlas:
    """The curves of one chute configuration over ``over`` in [lower, upper].

    Args:
        params, disc: the chute (``over`` is overridden along the curves).
        over: the second parameter, one of OVER (angles in degrees).
        depth_range: the window of h/d the atlas covers (seed branches run over it).
        seeds: number of one-parameter branches that seed the curves.
        kinds: the kinds of curves traced (default all of KINDS).
        chute: the chute of params and disc to use (default a new one).
        fit: trace each curve whose start state has yield surfaces on a copy of the mesh with
            vertices on them (:meth:`Chute.fitted`): no corners where they cross quadrature
            points, and cusps that converge at the elements' order.
    """

    def __init__(self, params: Parameters, disc: Discretization, over: str, lower: float,
                 upper: float, depth_range: tuple[float, float] = (1.0, 40.0), seeds: int = 8,
                 kinds: tuple[str, ...] = KINDS, chute: "Chute | None" = None,
                 fit: bool = False) -> None:
        _load_solvers()
        self.check(params, over, lower, upper, depth_range, seeds, kinds)
        self.kinds = tuple(kinds)
        self.params, self.over, self.lower, self.upper = params, over, lower, upper
        self.depth_range, self.nseeds = depth_range, seeds
        self.chute = chute or Chute(params, disc)
        self.fit = fit
        self.name, self.scale = PARAMETERS[over]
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
        gradients = {"depth_fold": None, "mdot_extremum": self.branch_cont.functionals["mdot"],
                     "holdup_extremum": unit_holdup}
        self.curves_of = {k: CurveContinuation(
            ExtendedSystem(self.base, mu, g, tol=1e-9), evaluate=self._evaluate,
            control=StepControl(ds=0.02, ds_min=1e-5, ds_max=0.5)) for k, g in gradients.items()}
        self.curves: list[Curve] = []
        self.seed_failures: list[dict] = []

    @staticmethod
    def check(params: Parameters, over: str, lower: float, upper: float,
              depth_range: tuple[float, float], seeds: int, kinds: tuple[str, ...]) -> None:
        """ValueError naming the first bad argument of an Atlas."""
        _load_solvers()
        if over not in OVER:
            raise ValueError(f"unknown atlas parameter {over!r}; one of {list(OVER)}")
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise ValueError(f"need finite from < to, got from = {lower}, to = {upper}")
        for bound in (lower, upper):
            params.replace(**{PARAMETERS[over][0]: bound})
        if not (0 < depth_range[0] < depth_range[1]):
            raise ValueError(f"need 0 < depth-min < depth-max, got {depth_range}")
        if seeds < 1:
            raise ValueError(f"seeds = {seeds} must be at least 1")
        if not kinds or set(kinds) - set(KINDS):
            raise ValueError(f"kinds {list(kinds)}: choose from {list(KINDS)}")

    def _evaluate(self) -> dict:
        m = self.chute.model
        return dict(m.evaluate(), **{self.over: m.scalar(self.name) / self.scale})

    def _set_over(self, value: float) -> None:
        """Load the parameter set with ``over`` = value into the chute (user units)."""
        self.chute.params = self.params.replace(**{self.name: value})
        self.chute.model.set_parameters(self.chute.params)

    # --- seeds ------------------------------------------------------------------------------
    def seed_values(self) -> np.ndarray:
        return np.linspace(self.lower, self.upper, self.nseeds + 2)[1:-1] if self.nseeds > 1 \
            else np.array([0.5 * (self.lower + self.upper)])

    def seeds_at(self, value: float) -> tuple[list[tuple[str, Point]], str | None]:
        """(kind, branch point) of every fold and extremum on the branch from a thin layer at
        ``over`` = value, h/d over depth_range, and why the branch stopped early (None if it
        did not).  Hold-up extrema are bracketed by sign changes of dH/ds between branch points
        (the nearer point is the seed)."""
        self._set_over(value)
        found: list[tuple[str, Point]] = []
        prev: Point | None = None
        lo, hi = self.depth_range
        failure = None
        try:
            for item in self.chute.branch(lo, hi):
                _finite(item.point if isinstance(item, Event) else item)
                if isinstance(item, Event):
                    if item.kind == "fold":
                        found.append(("depth_fold", item.point))
                    elif item.name == "mdot":
                        found.append(("mdot_extremum", item.point))
                    continue
                k = self.holdup_index
                if prev is not None and prev.tangent[k] * item.tangent[k] < 0:
                    near = min((prev, item), key=lambda p: abs(p.tangent[k]))
                    found.append(("holdup_extremum", near))
                prev = item
        except ConvergenceError as err:
            failure = str(err)         # the seeds found before the branch stalled are kept
        finally:
            self._set_over(value)
        return found, failure

    # --- curves -----------------------------------------------------------------------------
    def _start(self, kind: str, seed: Point, value: float) -> Point:
        """The curve point at ``over`` = value from a branch point near it (Newton on the
        extended system at fixed mu)."""
        cont = self.curves_of[kind]
        cont.sys.reference = self.branch_cont.weight * seed.tangent / \
            self.branch_cont.norm(seed.tangent)
        Y = np.concatenate([seed.X, [value * self.scale]])
        return cont.solve_at(Y, value * self.scale)

    def covered(self, kind: str, point: Point, tol: float = 1e-6) -> bool:
        """True if ``point`` lies on a traced curve of this kind: the curve solved exactly at
        the point's parameter value (from its nearest point) has the same depth to ``tol``.
        Where the curve's point is on another mesh (a fitted one), ``point`` is first carried
        onto that mesh's curve (:meth:`_carry`), so that like is compared with like."""
        value = point.values[self.over]
        for curve in self.curves:
            if curve.kind != kind:
                continue
            pts = curve.points
            for i in range(len(pts) - 1):
                a, b = pts[i][self.over], pts[i + 1][self.over]
                if (a - value) * (b - value) > 0:
                    continue
                near = i if abs(a - value) <= abs(b - value) else i + 1
                if abs(pts[near]["depth"] - point.values["depth"]) > \
                        0.2 * (1.0 + point.values["depth"]):
                    continue
                try:
                    on = self._solve_on(curve, near, value)
                    here = point if curve.owners[near] is self else \
                        self._carry(kind, point.X, curve.owners[near])
                except ConvergenceError:
                    continue
                depth = here.values["depth"]
                if abs(on.values["depth"] - depth) <= tol * (1.0 + depth):
                    return True
        return False

    def _meets(self, kind: str, row: dict) -> int | None:
        """The index of a curve of ``kind`` traced before whose polyline passes within MEET of
        ``row`` in ``over`` (relative to the range), h/d, mdot* and H (relative), or None.  A
        curve that stopped short of a seed lying on its continuation (a failed refit, a
        corner) is met again by the curve traced from that seed, which would otherwise retrace
        it."""
        keys = (self.over, "depth", "mdot", "holdup")
        here = np.array([row[q] for q in keys])
        scale = np.array([self.upper - self.lower, *(1.0 + np.abs(here[1:]))])
        here = here / scale
        for k, curve in enumerate(self.curves):
            if curve.kind != kind or len(curve.points) < 2:
                continue
            pts = np.array([[p[q] for q in keys] for p in curve.points]) / scale
            a, d = pts[:-1], np.diff(pts, axis=0)
            length2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
            s = np.clip(np.sum((here - a) * d, axis=1) / length2, 0.0, 1.0)
            if np.min(np.linalg.norm(a + s[:, None] * d - here, axis=1)) <= MEET:
                return k
        return None

    def _solve_on(self, curve: Curve, index: int, value: float) -> Point:
        """The point of ``curve`` at ``over`` = value, by Newton from its point ``index``."""
        cont = curve.owners[index].curves_of[curve.kind]
        Y, cont.sys.reference = curve.states[index]
        return cont.solve_at(Y, value * self.scale)

    def trace(self, kind: str, start: Point, report: Callable[[str], None] = lambda s: None
              ) -> Curve:
        """The curve through ``start`` continued both ways until its ends, across the corners
        where it stalls (:meth:`_corner`, at most MAX_CORNERS per direction).  With ``fit`` it
        is traced on copies of the mesh with vertices on the yield surfaces of its states
        (:meth:`_carry`): from the start, and again from each point where a yield surface has
        moved far from its vertex or yield surfaces appear (:meth:`_refit_due`); on the plain
        mesh where there is none."""
        disc = self.chute.model.disc
        begin = self
        if self.fit:
            try:
                self._load(start.X)
                fitted = self._on(disc, True)
                start, begin = self._carry(kind, start.X, fitted), fitted
            except (ValueError, ConvergenceError):
                pass                      # no yield surface, or the fitted solve failed
        start_reference = begin.curves_of[kind].sys.reference
        halves = []
        ends = []
        cusps: list[dict] = []
        corners: list[dict] = []
        closed = False
        for direction in (1.0, -1.0):
            if closed:
                break
            atlas = begin
            cont = atlas.curves_of[kind]
            cont.sys.reference = start_reference
            pts: list[Point] = []
            refs: list[np.ndarray] = []
            owners: list[Atlas] = []

            def keep(p: Point) -> None:
                pts.append(p)
                refs.append(cont.sys.reference)
                owners.append(atlas)

            end = None
            leg, leg_start, leg_direction, first = 0, start, direction, direction > 0
            passed = 0
            fit_from = 0                   # no refit before this point (after a failed one)
            while end is None:
                stalled, creeping, refit = None, False, None
                try:
                    for item in cont.march(leg_start, lambda p: False,
                                           max_points=MAX_CURVE_POINTS - len(pts),
                                           direction=leg_direction, include_start=first):
                        if isinstance(item, Event):      # a turn in mu: a cusp, kept as a point
                            cusps.append(atlas._cusp_row(kind, item.point))
                            keep(item.point)
                            continue
                        if pts and atlas is begin and owners[-1] is begin and len(pts) > 4 \
                                and begin._closes(start, pts[-1], item):
                            closed, end = True, "closed curve: it returns to its start"
                            break
                        reason = atlas._leaves(item)
                        if reason:
                            keep(atlas._clip(cont, pts[-1] if pts else leg_start, item, reason))
                            end = reason
                            break
                        keep(item)
                        joined = self._meets(kind, atlas._row(item))
                        if joined is not None:
                            end = (f"runs into curve {joined} (the same curve, traced from "
                                   "another seed)")
                            break
                        if self.fit and len(pts) >= fit_from and atlas._refit_due():
                            refit = item
                            break
                        if self._creeps(pts[leg:]):
                            stalled = (f"continuation creeps ({CREEP[0]} steps of arclength "
                                       f"below {CREEP[1]:g})")
                            creeping = True
                            break
                        report(f"{kind}: {len(pts)} points, {self.over} = "
                               f"{item.values[self.over]:.5g}, h/d = {item.values['depth']:.4f}")
                    else:
                        end = f"stopped after {MAX_CURVE_POINTS} points"
                except ConvergenceError as err:
                    stalled = str(err)
                if refit is not None:             # the same point on a mesh fitted anew
                    # the way the march went (h/d, over): its last step
                    way = refit.X[-2:] - (pts[-2] if len(pts) > 1 else leg_start).X[-2:]
                    # hold what changes most along the curve here: h/d, or over (relative to
                    # the windows)
                    hold_depth = abs(way[0]) / (self.depth_range[1] - self.depth_range[0]) > \
                        abs(way[1]) / (self.scale * (self.upper - self.lower))
                    try:
                        carried = None
                        for fit in (True, False):   # this plain atlas if no yield surface is left
                            try:
                                atlas._load(refit.X)
                                other = atlas._on(disc, True) if fit else self
                                carried = other, atlas._carry(kind, refit.X, other, hold_depth)
                                break
                            except (ValueError, ConvergenceError) as err:
                                failure = err
                                fit_from = len(pts) + REFIT_PAUSE
                        if carried is None:
                            raise ConvergenceError(str(failure))
                    except ConvergenceError as err:
                        end = f"no state on a mesh fitted anew or the plain one there: {err}"
                        break
                    atlas, leg_start = carried
                    cont = atlas.curves_of[kind]
                    leg_direction = 1.0 if float(leg_start.tangent[-2:] @ way) >= 0 else -1.0
                    leg, first = len(pts), False
                    keep(leg_start)
                    continue
                if stalled is None:
                    break
                # a stuck march may sit at a corner; a creeping one is in a run of them, where
                # passing one corner only leads to the next
                turn = atlas._corner(cont, pts[-1]) \
                    if pts and not creeping and passed < MAX_CORNERS else None
                if turn is None:
                    why = atlas._stall_reason(cont, pts[-1] if pts else leg_start, creeping)
                    end = f"{stalled}: {why}"
                    break
                point, turns = turn
                corners.append(dict(atlas._row(pts[-1]), turns=turns))
                passed += 1
                keep(point)
                leg, leg_start, leg_direction, first = len(pts) - 1, point, 1.0, False
            if not pts:
                pts, refs, owners = [start], [start_reference], [begin]
            halves.append(list(zip(pts, refs, owners)))
            ends.append(dict(self._row(pts[-1]), reason=end))
        both = halves[0] if len(halves) == 1 else halves[1][::-1] + halves[0]
        curve = Curve(kind, [self._row(p) for p, _, _ in both], cusps, ends,
                      [(p.X, r) for p, r, _ in both], corners, [a for _, _, a in both])
        self.curves.append(curve)
        return curve

    def _refit_due(self) -> bool:
        """True if the mesh of this atlas should be fitted anew at its current state: on a
        fitted mesh a yield surface has moved far from its vertex (a segment of the map
        stretched or compressed more than 3 times) or two of them have come within FIT_GAP[0]
        cells (a locked part or shear band about to vanish, where the fitted map degenerates);
        on the plain mesh the state has yield surfaces at least FIT_GAP[1] cells apart."""
        m = self.chute.model
        stretch = m.stretches()
        if not len(stretch):
            try:
                self.chute.yield_fit(gap=FIT_GAP[1])
                return True
            except ValueError:
                return False
        cells = np.diff([0, *m.yield_vertices, m.disc.cells]) * stretch   # segments, in cells
        return bool(np.any((stretch < 1 / 3) | (stretch > 3.0))
                    or np.any(cells[1:-1] < FIT_GAP[0]))

    def _one_sided(self, cont: CurveContinuation, p: Point, side: float) -> np.ndarray:
        """The curve's tangent from the matrix at p + side * CORNER[0] * t (p's tangent t),
        oriented along t: the direction of the curve just beyond (side 1) or before (-1) p."""
        reference = cont.sys.reference
        try:
            return cont.tangent(p.X + side * CORNER[0] * p.tangent, p.tangent)
        finally:
            cont.sys.reference = reference

    def _corner(self, cont: CurveContinuation, p: Point) -> tuple[Point, bool] | None:
        """The curve continued beyond a corner at its last point ``p``, where the march
        stalls: the matrix, hence the tangent, changes abruptly across it (a constitutive
        threshold crossed at a quadrature point; docs/atlas.md), so no smooth predictor
        reaches the other side.  The tangent from the matrix just beyond (either sign, but not
        back along the curve) is the predictor of a short step (CORNER[1]); None if p is no
        corner (the tangents before and after agree) or neither step converges.  ``turns``:
        the curve reverses in over there (a pair is born at the corner)."""
        try:
            after = self._one_sided(cont, p, 1.0)
            before = self._one_sided(cont, p, -1.0)
        except ConvergenceError:
            return None
        w = cont.weight
        if not (np.all(np.isfinite(after)) and np.all(np.isfinite(before))) \
                or float(np.sum(w * after * before)) > CORNER[2]:
            return None
        plain = cont.control
        cont.control = StepControl(ds=CORNER[1], ds_min=CORNER[1] / 8, ds_max=CORNER[1])
        try:
            for sign in (1.0, -1.0):
                t = sign * after
                if float(np.sum(w * t * p.tangent)) < -CORNER[2]:
                    continue                               # back along the curve
                try:
                    for q in cont.march(Point(p.X, t, p.s, 0, p.values), lambda q: True,
                                        max_points=1, include_start=False, events=False):
                        if self._leaves(q) is None:
                            return q, bool(t[-1] * p.tangent[-1] < 0)
                except ConvergenceError:
                    continue
        finally:
            cont.control = plain
        return None

    def _stall_reason(self, cont: CurveContinuation, p: Point, creeps: bool) -> str:
        """Why the curve stops at ``p``: a corner it cannot pass, many closely spaced corners
        (``creeps``: the march still advances, in tiny steps), or a singular point."""
        try:
            before, after = (self._one_sided(cont, p, side) for side in (-1.0, 1.0))
            corner = float(np.sum(cont.weight * before * after)) <= CORNER[2]
        except ConvergenceError:
            corner = False
        if corner:
            return ("at a corner of the curve (the tangent turns abruptly there)" if creeps else
                    "a corner of the curve it cannot pass (the tangent turns abruptly there)")
        if creeps:
            return ("the extended Newton converges on tiny steps only (a run of closely spaced "
                    "corners of the curve)")
        return "near a singular point of the branch"

    def _cusp_row(self, kind: str, turn: Point) -> dict:
        """The cusp at a turn of ``over`` on a ``kind`` curve, from the pairs of curve points
        born there.  The turn is where d over/ds changes sign: over - over_c ~ a s^2 along the
        curve, so its h/d carries the noise of the curve's points in over divided by 2 a
        times the step (at 17.178 deg, docs/atlas.md: 4.8e-6 in h/d from 400 to 800 cells;
        from the pairs 4e-9).  At over_c + delta (the side of the pair) the curve has two
        points, reached by marching both ways from the turn and solved at that fixed over
        (regular there) to the tightest tolerance of PAIR[2] that Newton reaches; the mean of
        their h/d (mdot*, H) is the cusp's plus O(delta), and two offsets, delta = PAIR[0]
        |over_c| and delta / 4, extrapolate that away.  over_c is the turn's.  The turn's own
        values if a solve fails."""
        cont = self.curves_of[kind]
        reference, control = cont.sys.reference, cont.control
        tol, max_its = cont.sys.tol, cont.sys.max_its
        mu_c, keys = float(turn.X[-1]), ("depth", "mdot", "holdup")
        try:
            cont.control = StepControl(ds=PAIR[1], ds_min=PAIR[1] / 8, ds_max=PAIR[1])
            probe = next(iter(cont.march(turn, lambda p: True, max_points=1,
                                         include_start=False, events=False)))
            bend = (float(probe.X[-1]) - mu_c) / PAIR[1] ** 2      # a, in arclength
            if bend == 0.0:
                return self._row(turn)
            delta = PAIR[0] * abs(mu_c)
            s = math.sqrt(delta / abs(bend))     # the arclength out to the pair at delta
            cont.control = StepControl(ds=s / 4, ds_min=s / 64, ds_max=s / 4)
            sides = []
            for way in (1.0, -1.0):              # along the curve past over_c + delta
                cont.sys.reference = reference
                pts = [turn] + list(cont.march(
                    turn, lambda p: abs(float(p.X[-1]) - mu_c) >= delta, max_points=40,
                    direction=way, include_start=False, events=False))
                sides.append((pts, cont.sys.reference))
            cont.sys.max_its, means = PAIR[3], []
            for offset in (delta, 0.25 * delta):
                target = mu_c + math.copysign(offset, bend)
                pair = []
                for pts, ref in sides:           # Newton at fixed over from the nearest point
                    near = min(pts, key=lambda p: abs(float(p.X[-1]) - target))
                    for k, pair_tol in enumerate(PAIR[2]):   # as tight as this mesh allows
                        cont.sys.tol, cont.sys.reference = pair_tol, ref
                        try:
                            pair.append(cont.solve_at(near.X, target))
                            break
                        except ConvergenceError:
                            if k == len(PAIR[2]) - 1:
                                raise
                if cont.norm(pair[0].X - pair[1].X) < 1e-3 * s:    # the same point twice
                    return self._row(turn)
                means.append(np.array([0.5 * (pair[0].values[k] + pair[1].values[k])
                                       for k in keys]))
        except (ConvergenceError, StopIteration):
            return self._row(turn)
        finally:
            cont.sys.reference, cont.control = reference, control
            cont.sys.tol, cont.sys.max_its = tol, max_its
        cusp = (4.0 * means[1] - means[0]) / 3.0
        return {self.over: mu_c / self.scale, **dict(zip(keys, map(float, cusp)))}

    def _row(self, p: Point) -> dict:
        v = p.values
        return {k: float(v[k]) for k in (self.over, "depth", "mdot", "holdup")}

    def _closes(self, start: Point, a: Point, b: Point) -> bool:
        """The step a -> b passes within a tenth of its length of ``start``."""
        w = self.curves_of["depth_fold"].weight
        d, r = b.X - a.X, start.X - a.X
        length2 = float(np.sum(w * d * d))
        s = min(max(float(np.sum(w * d * r)) / length2, 0.0), 1.0) if length2 > 0 else 0.0
        gap = r - s * d
        return float(np.sum(w * gap * gap)) <= 0.01 * length2

    @staticmethod
    def _creeps(pts: list[Point]) -> bool:
        count, small = CREEP
        return len(pts) > count and pts[-1].s - pts[-count - 1].s < small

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

    def section(self, curve: Curve, value: float) -> list[dict]:
        """The curve's points at ``over`` = value exactly (one per crossing)."""
        out = []
        pts = curve.points
        for i in range(len(pts) - 1):
            a, b = pts[i][self.over], pts[i + 1][self.over]
            if (a - value) * (b - value) > 0 or a == b:
                continue
            if a == value and i > 0:
                continue
            near = i if abs(a - value) <= abs(b - value) else i + 1
            try:
                out.append(dict(self._row(self._solve_on(curve, near, value)), kind=curve.kind))
            except ConvergenceError:
                pass
        return out

    # --- checks -------------------------------------------------------------------------------
    def nearest(self, point: dict) -> tuple[Curve, int]:
        """The curve and index of the stored point nearest ``point`` (in over and h/d)."""
        return min(((c, i) for c in self.curves for i in range(len(c.points))),
                   key=lambda ci: abs(ci[0].points[ci[1]][self.over] - point[self.over])
                   + abs(ci[0].points[ci[1]]["depth"] - point["depth"]) / (1 + point["depth"]))

    def branch_starts(self, point: dict) -> list[tuple["Atlas", tuple, str]]:
        """Where to trace the one-parameter branches that check ``point`` (a cusp) from: the
        state of the nearest curve point as (atlas, (Y, kernel reference), mesh), first on this
        atlas's plain mesh and then, for a point of a fitted stretch, on its fitted mesh.

        A fitted state is carried to the plain mesh from the nearest point it can be carried
        from, stepping away from the cusp (at the cusp itself Newton at fixed ``over`` may
        have no solution on the other mesh).  The plain mesh comes first because a fitted mesh
        keeps a vertex on each yield surface of the state it was fitted to, and a branch
        through a window of h/d can pass where a locked part is born or vanishes, which it
        cannot follow (e = 0.9133, 40 cells: spurious folds, 5 against 1 where the plain mesh
        counts 3)."""
        curve, index = self.nearest(point)
        owner, state = curve.owners[index], curve.states[index]
        if owner is self:
            return [(self, state, "plain")]
        starts = [(owner, state, "fitted")]
        order = sorted(range(max(index - CHECK[1], 0), min(index + CHECK[1] + 1,
                                                           len(curve.points))),
                       key=lambda k: abs(k - index))
        for k in order:
            try:
                carried = curve.owners[k]._carry(curve.kind, curve.states[k][0], self)
            except ConvergenceError:
                continue
            return [(self, (carried.X, self.curves_of[curve.kind].sys.reference.copy()),
                     "plain")] + starts
        return starts

    def branch_near(self, point: dict, value: float, window: float, fine: float | None = None,
                    start: tuple["Atlas", tuple, str] | None = None) -> dict[str, list[dict]]:
        """The folds and extrema (rows of depth, mdot, holdup) on the one-parameter
        branch at ``over`` = value, h/d within ``window`` of ``point``: traced both ways by
        plain continuation in h/d from the state of the nearest curve point (``start``, one of
        :meth:`branch_starts`; default the first).  An independent check of a cusp: a pair on
        one side, none on the other.

        ``fine``: the arclength steps are at most ``fine`` within VERIFY_FINE[1] / VERIFY_FINE[0]
        times ``fine`` of the start (where a pair born at the cusp lies), so that no pair of
        folds or extrema narrower than a plain step is stepped over; the default steps beyond.
        Hold-up extrema (sign changes of dH/ds between points) are located like the others.
        """
        atlas, state, _ = start or self.branch_starts(point)[0]
        return atlas._branch_from(state, point, value, window, fine)

    def _branch_from(self, state: tuple[np.ndarray, np.ndarray], point: dict, value: float,
                     window: float, fine: float | None) -> dict[str, list[dict]]:
        """:meth:`branch_near` from a curve state (Y, kernel reference) of this atlas."""
        Y, reference = state
        self._set_over(value)
        lo, hi = point["depth"] - window, point["depth"] + window
        found: dict[str, list[dict]] = {k: [] for k in KINDS}
        # the branch point across the kernel direction from the curve state: regular at a fold
        b, cont = self.base, self.branch_cont
        t = reference / cont.weight
        b.arclength[:] = reference
        b.arclength_rhs = float(reference @ Y[:-1])
        b.solve(Y[:-1])
        X = b.get()
        start = Point(X, cont.tangent(X, t), 0.0, 0)
        k = self.holdup_index
        plain = cont.control
        stages = [(plain, lambda p: False)]
        if fine is not None:
            radius = fine * VERIFY_FINE[1] / VERIFY_FINE[0]
            stages.insert(0, (StepControl(ds=fine, ds_min=1e-4 * fine, ds_max=fine),
                              lambda p: p.s - start.s > radius))
        try:
            for direction in (1.0, -1.0):
                prev, first = start, True
                for control, far in stages:
                    cont.control = control
                    last = prev
                    for item in self.chute.trace(
                            "depth", prev, lambda p: far(p) or not lo <= p.X[-1] <= hi,
                            direction=direction if first else 1.0, include_start=False):
                        _finite(item.point if isinstance(item, Event) else item)
                        if isinstance(item, Event):
                            if item.kind == "fold":
                                found["depth_fold"].append(_values(item.point))
                            elif item.name == "mdot":
                                found["mdot_extremum"].append(_values(item.point))
                            continue
                        if last.tangent[k] * item.tangent[k] < 0:
                            at = cont.locate(last, item, lambda p: float(p.tangent[k]),
                                             float(last.tangent[k]), float(item.tangent[k]))
                            found["holdup_extremum"].append(_values(at))
                        last = item
                    if last is prev or not (lo <= last.X[-1] <= hi and far(last)):
                        break                  # out of the window, or the branch ended
                    prev, first = last, False
        finally:
            cont.control = plain
            self._set_over(value)
        return found

    def verify_offset(self, cusp: dict, window: float, delta: float
                      ) -> tuple[float, float | None]:
        """The offset from the cusp at which to count, at most ``delta``, and the expected
        arclength width of the pair there, from the curve points next to the cusp: near it
        over - over_c ~ sigma^2 and h/d - h/d_c ~ sigma (sigma the arclength from the cusp),
        so the pair at over_c + delta spans about window / 2 in h/d at the offset chosen (a
        cusp flat in over needs a small one) and lies 2 sigma(delta) apart.  No solve at fixed
        over (ill-conditioned exactly where the curve is flat in over)."""
        curve, i = self.nearest(cusp)
        Xc = curve.states[i][0][:-1]
        norm = curve.owners[i].branch_cont.norm
        sides = []
        for j in (i - 1, i + 1):
            if 0 <= j < len(curve.points) and curve.owners[j] is curve.owners[i]:
                p = curve.points[j]
                dmu = abs(p[self.over] - cusp[self.over])
                if dmu > 0:
                    sides.append((dmu, abs(p["depth"] - cusp["depth"]),
                                  norm(curve.states[j][0][:-1] - Xc)))
        if not sides:
            return delta, None
        for dmu, ddepth, _ in sides:
            if ddepth > 0:
                delta = min(delta, dmu * (0.25 * window / ddepth) ** 2)
        width = 2.0 * sum(ds * math.sqrt(delta / dmu) for dmu, _, ds in sides) / len(sides)
        return delta, width

    def verify(self, cusp: dict, kind: str, delta: float = VERIFY[0], window: float = VERIFY[1]
               ) -> dict:
        """Check a cusp on one-parameter branches in h/d near it (plain continuation, not the
        extended system that found it).

        ``verify_mesh``: "plain", or "fitted" where the branches on the plain mesh failed
        (:meth:`branch_starts`).  ``branch_counts``: the points of ``kind`` within h/d +-
        window of the cusp on the branches at over = cusp -+ ``delta``; ``verified``: they
        differ by two (a pair is born
        at the cusp) and the pair closes up towards the cusp: on the branch at a quarter of the
        offset the gap of the kind's quantity (h/d, mdot* or H) between the two points of the
        pair (the two closest in h/d) is ``closing`` times smaller (4^(3/2) = 8 at a cusp;
        below VERIFY_CLOSING the cusp is not verified).  None (with ``verify_error``) if a
        branch failed.

        The offset (at most ``delta``) and the step come from the curve (:meth:`verify_offset`),
        the counts and gaps from the branches alone, which take steps of VERIFY_FINE[0] times
        the expected pair width near the cusp state (``fine`` of :meth:`branch_near`): a pair
        narrower than a plain continuation step is not stepped over.
        """
        value = cusp[self.over]
        delta, width = self.verify_offset(cusp, window, delta)
        fine = None if width is None else VERIFY_FINE[0] * width
        out: dict = {"delta": delta, "pair_width": width, "branch_counts": None}
        key = QUANTITY[kind]

        def gap(rows: list[dict]) -> float:
            pairs = sorted((abs(a["depth"] - b["depth"]), abs(a[key] - b[key]))
                           for i, a in enumerate(rows) for b in rows[i + 1:])
            return pairs[0][1] if pairs else math.nan

        starts = self.branch_starts(cusp)
        for n, start in enumerate(starts):      # the plain mesh; a fitted one if that fails
            out["verify_mesh"] = start[2]
            try:
                found = [self.branch_near(cusp, value + d, window, fine, start)[kind]
                         for d in (-delta, delta)]
                out["branch_counts"] = counts = [len(f) for f in found]
                if abs(counts[0] - counts[1]) != 2:
                    return dict(out, verified=False)
                side = 1 if counts[1] > counts[0] else 0
                closer = self.branch_near(cusp, value + (2 * side - 1) * delta / 4, window,
                                          None if fine is None else fine / 2, start)[kind]
                break
            except ConvergenceError as err:
                if n == len(starts) - 1:
                    return dict(out, verified=None, verify_error=str(err))
        wide, narrow = gap(found[side]), gap(closer)
        closing = wide / narrow if narrow > 0 else math.nan
        out["closing"] = closing if math.isfinite(closing) else None
        return dict(out, verified=bool(math.isfinite(closing) and closing >= VERIFY_CLOSING))

    # --- other meshes -------------------------------------------------------------------------
    def _load(self, Y: np.ndarray) -> float:
        """Load a curve state Y = (X, over) into this atlas's chute; ``over`` in user units."""
        value = float(Y[-1]) / self.scale
        self._set_over(value)
        self.base.set(Y[:-1])
        return value

    def _on(self, disc: Discretization, fit: bool) -> "Atlas":
        """An atlas of these parameters on the mesh ``disc``: plain, or (``fit``) with vertices
        on the yield surfaces of this chute's current state (ValueError if it has none, or two
        fewer than FIT_GAP[0] cells apart)."""
        chute = self.chute.fitted(disc, FIT_GAP[0]) if fit else Chute(self.chute.params, disc)
        return Atlas(self.params, disc, self.over, self.lower, self.upper, self.depth_range, 1,
                     self.kinds, chute=chute)

    def _carry(self, kind: str, Y: np.ndarray, other: "Atlas", hold_depth: bool = False
               ) -> Point:
        """The point of ``other``'s ``kind`` curve at the ``over`` (or with ``hold_depth`` the
        h/d) of Y, a state of this atlas's ``kind`` curve: the state loaded into ``other``'s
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

    def cusp_on(self, curve: Curve, cusp: dict, disc: Discretization, fit: bool,
                plain: "Atlas | None" = None) -> dict:
        """``cusp`` of ``curve`` located again on the mesh ``disc``, with a vertex on the yield
        surface of the locked plug if ``fit`` (:meth:`Chute.fitted`; ValueError if the state
        has no single yield surface): the state of the curve's point next to the cusp is
        carried to that mesh and solved onto its curve there at the point's ``over`` (the first
        point CHECK[0] of the range away from the cusp: closer, ``over`` is near its turn and
        Newton at fixed ``over`` fails), and that curve is marched towards the cusp (CHECK[1]
        steps; the other way if that finds none) to its turn in ``over``, which is returned
        (ConvergenceError if there is none).  ``plain``: an atlas on ``disc`` to reuse when not
        ``fit``."""
        i = min(range(len(curve.points)), key=lambda k: abs(curve.points[k][self.over] -
                cusp[self.over]) + abs(curve.points[k]["depth"] - cusp["depth"]))
        way = -1 if i > 0 else 1
        j = i + way
        while 0 < j < len(curve.points) - 1 and abs(curve.points[j][self.over] - cusp[self.over]) \
                < CHECK[0] * (self.upper - self.lower):
            j += way
        owner, Y = curve.owners[j], curve.states[j][0]
        owner._load(Y)
        other = owner._on(disc, True) if fit else plain or owner._on(disc, False)
        start = owner._carry(curve.kind, Y, other)
        cont = other.curves_of[curve.kind]
        start_reference = cont.sys.reference
        toward = curve.states[i][0][-2:] - curve.states[j][0][-2:]      # (h/d, over)
        first = 1.0 if float(start.tangent[-2:] @ toward) >= 0 else -1.0
        for direction in (first, -first):   # towards the cusp; the other way if not found
            cont.sys.reference = start_reference
            for item in cont.march(start, lambda p: False, max_points=CHECK[1],
                                   direction=direction):
                if isinstance(item, Event):
                    return other._cusp_row(curve.kind, item.point)
        raise ConvergenceError(f"no turn in {self.over} within {CHECK[1]} steps")

    def mesh_check(self, cells: int, report: Callable[[str], None] = lambda s: None
                   ) -> Iterator[dict]:
        """Per cusp (in the order of :meth:`result`, one at a time) its location on ``cells``
        and 2 ``cells`` cells (same elements; vertices on the yield surfaces where the state
        has them) and the relative changes of ``over``, h/d and mdot* between the two: the
        mesh error of the cusp on the coarser of the two meshes.  The plain atlases of the two
        meshes are built once and serve every cusp."""
        meshes = [dataclasses.replace(self.chute.model.disc, cells=n) for n in (cells, 2 * cells)]
        plain: dict[Discretization, Atlas] = {}
        done = 0
        for curve in self.curves:
            for cusp in curve.cusps:
                done += 1
                report(f"mesh check of cusp {done}: {curve.kind} at {self.over} "
                       f"{cusp[self.over]:.6g}, on {cells} and {2 * cells} cells")
                fit, rows = True, []
                try:
                    for mesh in meshes:
                        if fit:
                            try:
                                rows.append(self.cusp_on(curve, cusp, mesh, True))
                                continue
                            except ValueError:  # no yield surface to fit: plain meshes
                                fit = False
                        if mesh not in plain:
                            plain[mesh] = self._on(mesh, False)
                        rows.append(self.cusp_on(curve, cusp, mesh, False, plain[mesh]))
                except ConvergenceError as err:
                    yield {"cells": [cells, 2 * cells], "fitted": fit, "error": str(err)}
                    continue
                keys = (self.over, "depth", "mdot")
                yield {"cells": [cells, 2 * cells], "fitted": fit,
                       **{k: [r[k] for r in rows] for k in keys},
                       "change": {k: abs(rows[0][k] - rows[1][k]) / abs(rows[1][k])
                                  for k in keys}}

    # --- the whole atlas ----------------------------------------------------------------------
    def run(self, report: Callable[[str], None] = lambda s: None) -> dict:
        """Seed, trace every curve, and collect cusps (verified) and ends (JSON-ready)."""
        self.seed_failures.clear()
        for planned in self.seed_values():
            # a seed branch that fails (a Newton failure while locating a fold) is traced
            # again a little off, where the same breakdown is unlikely
            for value in planned + SEED_SHIFTS * (self.upper - self.lower):
                report(f"seeding at {self.over} = {value:.6g}")
                seeds, failure = self.seeds_at(value)
                if failure is None:
                    break
                self.seed_failures.append({self.over: float(value), "reason": failure})
            for kind, seed in seeds:
                if kind not in self.kinds:
                    continue
                try:
                    start = self._start(kind, seed, value)
                except ConvergenceError:
                    continue
                reference = self.curves_of[kind].sys.reference   # covered() solves on others
                if not self.covered(kind, start):
                    self.curves_of[kind].sys.reference = reference
                    self.trace(kind, start, report)
        return self.result(verify=True)

    def result(self, verify: bool = False) -> dict:
        """The curves traced so far, their cusps (checked on one-parameter branches if
        ``verify``) and ends (JSON-ready)."""
        cusps = [dict(c, kind=curve.kind, **(self.verify(c, curve.kind) if verify else {}))
                 for curve in self.curves for c in curve.cusps]
        ends = [dict(e, kind=curve.kind, curve=i) for i, curve in enumerate(self.curves)
                for e in curve.ends]
        return {"parameter": self.over, "range": [self.lower, self.upper],
                "depth_range": list(self.depth_range),
                "curves": [{"kind": c.kind, "points": c.points} for c in self.curves],
                "cusps": cusps, "ends": ends, "seed_failures": self.seed_failures,
                "corners": [dict(c, kind=curve.kind, curve=i) for i, curve in
                            enumerate(self.curves) for c in curve.corners]}


# --- sweeps over a third parameter, distributed over MPI ------------------------------------------
SWEEPABLE = {"e": "e", "e_w": "e_w", "specularity": "specularity", "phi": "phi",
             "delta": "delta", "pf": "p_f", "p_f": "p_f"}


def parse_sweep(spec: str) -> tuple[str, np.ndarray]:
    """"NAME=FROM:TO:COUNT" -> (Parameters field, the COUNT values from FROM to TO)."""
    try:
        name, rest = spec.split("=")
        lo, hi, count = rest.split(":")
        lo, hi, count = float(lo), float(hi), int(count)
    except ValueError:
        raise ValueError(f"--sweep {spec!r}: use NAME=FROM:TO:COUNT, e.g. e=0.85:0.95:11") from None
    if name not in SWEEPABLE:
        raise ValueError(f"--sweep {spec!r}: NAME is one of {sorted(set(SWEEPABLE) - {'p_f'})}")
    if count < 1 or not (math.isfinite(lo) and math.isfinite(hi)) or (count > 1 and lo == hi):
        raise ValueError(f"--sweep {spec!r}: need finite FROM != TO and COUNT >= 1")
    return SWEEPABLE[name], np.linspace(lo, hi, count)


def write_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader sees the old file or the whole new one
    (temporary file, fsync, rename)."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class CostlyEndFirst:
    """The tasks of a sweep, in the order of the swept parameter, handed out from its costlier
    end: the two ends first, then always the next task from the end that looks costlier.  An
    end's cost is the time of its newest finished task, or the time so far of its newest task
    while that has run longer; on a tie, the end with a task still running.  The cost of an
    atlas tends to change steadily along a swept parameter, so this hands the tasks out longest
    first, the order that keeps the tail of a sweep short, without knowing their costs in
    advance.

    Args:
        clock: the time in seconds (a test passes its own).
    """

    def __init__(self, tasks: list, clock: Callable[[], float] = time.perf_counter) -> None:
        import threading
        from collections import deque

        self._tasks, self._clock, self._lock = deque(tasks), clock, threading.Lock()
        self._newest: dict[int, list] = {}      # end (0: low, 1: high) -> [start, finished]
        # end -> (start, time) of its newest finished task
        self._last: dict[int, tuple[float, float]] = {0: (-math.inf, 0.0), 1: (-math.inf, 0.0)}
        self._running: dict[int, tuple] = {}    # rank -> (end, [start, finished]) of its task

    def _cost(self, end: int, now: float) -> tuple[float, bool]:
        start, finished = self._newest[end]
        running = not finished
        return max(self._last[end][1], now - start if running else 0.0), running

    def take(self, rank: int):
        """The next task for ``rank``, which has finished its previous one; None when none is
        left."""
        with self._lock:
            now = self._clock()
            if rank in self._running:
                end, record = self._running.pop(rank)
                record[1] = True
                if record[0] > self._last[end][0]:   # an older task of that end says less
                    self._last[end] = (record[0], now - record[0])
            if not self._tasks:
                return None
            end = (0 if 0 not in self._newest else 1 if 1 not in self._newest else
                   int(self._cost(1, now) > self._cost(0, now)))
            task = self._tasks.pop() if end else self._tasks.popleft()
            self._newest[end] = record = [now, False]
            self._running[rank] = (end, record)
            return task


def distribute(tasks: CostlyEndFirst, run: Callable[[object], None], comm=None,
               poll: float = 0.02) -> None:
    """Run ``run(task)`` for every task over the ranks of ``comm`` (default COMM_WORLD) with
    dynamic load balancing: rank 0 holds the queue and serves requests from a thread (polling,
    so it does not spin a core) while it runs tasks itself; every rank asks for the next task
    when it is free.  Returns on every rank when all tasks are done."""
    import threading

    from mpi4py import MPI

    comm = MPI.COMM_WORLD if comm is None else comm
    rank, size = comm.Get_rank(), comm.Get_size()

    if rank == 0:
        def serve() -> None:
            finished = 0
            while finished < size - 1:
                request = comm.irecv(source=MPI.ANY_SOURCE, tag=1)
                while True:
                    ready, source = request.test()
                    if ready:
                        break
                    time.sleep(poll)
                task = tasks.take(source)
                comm.send(task, dest=source, tag=2)
                finished += task is None

        server = threading.Thread(target=serve, daemon=True)
        server.start()
        while (task := tasks.take(0)) is not None:
            run(task)
        server.join()
    else:
        while True:
            comm.send(rank, dest=0, tag=1)
            task = comm.recv(source=0, tag=2)
            if task is None:
                break
            run(task)
    comm.Barrier()


# --- command line (the `granflow atlas` subcommand) --------------------------------------------
FIG7_THETA, TABLE3_DEPTH = 15.0, 9.89


def add_arguments(p) -> None:
    """The options of ``granflow atlas`` (the parameter and mesh options come from the CLI)."""
    p.add_argument("--over", default="theta", choices=list(OVER),
                   help="the second parameter of the curves (default theta; angles in degrees)")
    p.add_argument("--from", dest="lower", type=float, required=True, help="lower end of --over")
    p.add_argument("--to", dest="upper", type=float, required=True, help="upper end of --over")
    p.add_argument("--depth-min", type=float, default=1.0, help="h/d window: lower end (1)")
    p.add_argument("--depth-max", type=float, default=40.0, help="h/d window: upper end (40)")
    p.add_argument("--seeds", type=int, default=8, help="one-parameter branches from a thin "
                   "layer that seed the curves, spread over the range (default 8)")
    p.add_argument("--kinds", default=",".join(KINDS), help="comma-separated kinds of curves "
                   f"to trace (default all: {','.join(KINDS)})")
    p.add_argument("--out", default="atlas", help="output folder (default atlas/)")
    p.add_argument("--fit", action="store_true", help="trace curves whose states have locked "
                   "parts on meshes with vertices on their yield surfaces (smooth curves)")
    p.add_argument("--mesh-check", type=int, metavar="CELLS", help="locate every cusp again "
                   "on CELLS and 2 CELLS cells, with vertices on the yield surfaces of the "
                   "locked parts, and report the change (each cusp's mesh_check)")
    p.add_argument("--sweep", help="NAME=FROM:TO:COUNT: one atlas per value of e, e_w, "
                   "specularity, phi, delta or pf (run under mpiexec to use several ranks)")
    p.add_argument("--resume", action="store_true", help="with --sweep: skip the tasks already "
                   "written to OUT/tasks by an interrupted run of the same arguments")


def _atlas(params: Parameters, disc: Discretization, args) -> Atlas:
    return Atlas(params, disc, args.over, args.lower, args.upper,
                 (args.depth_min, args.depth_max), args.seeds, tuple(args.kinds.split(",")),
                 fit=args.fit)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during the mesh check of an atlas: ``result`` holds the verified atlas and the
    checks finished so far."""

    def __init__(self, result: dict) -> None:
        super().__init__()
        self.result = result


def _run_atlas(atlas: Atlas, args, report) -> dict:
    """The atlas's result with its sections at the Fig 7 inclination and the run's facts."""
    t0 = time.perf_counter()
    result = atlas.run(report)
    if args.mesh_check:
        try:
            checks = atlas.mesh_check(args.mesh_check, report)
            for cusp, check in zip(result["cusps"], checks):
                cusp["mesh_check"] = check
        except KeyboardInterrupt as err:      # the verified cusps and the checks so far stay
            raise Interrupted(result) from err
    disc = atlas.chute.model.disc
    sections = [s for c in atlas.curves for s in atlas.section(c, FIG7_THETA)] \
        if args.over == "theta" and args.lower <= FIG7_THETA <= args.upper else []
    result.update(sections=sections, cells=disc.cells, degree=disc.degree,
                  wall_time_s=time.perf_counter() - t0)
    return result


def command(args, params: Parameters) -> int:
    """``granflow atlas``: one atlas, or with --sweep one per value (over MPI ranks)."""
    import json

    from ..io.console import Progress

    line = Progress()

    def progress(message: str) -> None:
        line.update(message) if message else line.done()

    _load_solvers()
    disc = Discretization(cells=args.cells, degree=args.degree)
    if args.lower >= args.upper:
        raise ValueError(f"need --from < --to, got {args.lower} and {args.upper}")
    if args.mesh_check is not None and args.mesh_check < 4:
        raise ValueError(f"--mesh-check {args.mesh_check}: need at least 4 cells")
    if args.sweep:
        return _sweep_command(args, params, disc)
    if args.resume:
        raise ValueError("--resume continues a --sweep")
    from mpi4py import MPI
    if MPI.COMM_WORLD.Get_rank() != 0:          # one atlas is one task: rank 0 solves it
        return 0
    t0 = time.perf_counter()
    atlas = _atlas(params, disc, args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        result = _run_atlas(atlas, args, lambda s: progress(
            f"atlas: {s} ({time.perf_counter() - t0:.0f} s)"))
    except KeyboardInterrupt as err:
        progress("")
        kept = err.result if isinstance(err, Interrupted) else atlas.result()
        write_atomic(out / "atlas.json", json.dumps(kept, indent=1))
        write_tables(kept, out)
        what = "cusps verified, mesh check cut short" if isinstance(err, Interrupted) \
            else "cusps not verified"
        print(f"granflow atlas: interrupted; the {len(atlas.curves)} curves traced so far "
              f"are in {out}/ ({what})", file=sys.stderr)
        return 130
    progress("")
    if args.over == "theta" and args.lower <= FIG7_THETA <= args.upper \
            and args.plane == "smooth" and params.p_f == 1.0:
        result["table3"] = _table3(params, disc)
    write_atomic(out / "atlas.json", json.dumps(result, indent=1))
    write_tables(result, out)
    regime_map(result, out / "regime_map.png", title=f"{args.plane} plane, {args.theory}")
    summary = dict(result, out=str(out))
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        where = ", ".join(f"{c['kind']} at {args.over} {c[args.over]:.5f}"
                          for c in result["cusps"])
        print(f"{len(result['curves'])} curves, {len(result['cusps'])} cusps ({where}); "
              f"written to {out}/")
    if not result["curves"]:
        print(f"granflow atlas: no fold or extremum found on the seed branches in "
              f"{args.over} [{args.lower:g}, {args.upper:g}]", file=sys.stderr)
        return 1
    return 0


def _table3(params: Parameters, disc: Discretization) -> dict:
    """The paper's Table 3 point (15 deg, h/d = 9.89), the first state from a thin layer."""
    chute = Chute(params.replace(theta=FIG7_THETA), disc)
    v = chute.solve("depth", TABLE3_DEPTH).values
    return {"theta": FIG7_THETA, "depth": v["depth"], "mdot": v["mdot"], "holdup": v["holdup"]}


def write_tables(result: dict, out: Path) -> None:
    """curves.csv, cusps.csv and ends.csv of one atlas into ``out``."""
    over = result["parameter"]
    keys = (over, "depth", "mdot", "holdup")
    rows = [[i, c["kind"], *(p[k] for k in keys)] for i, c in enumerate(result["curves"])
            for p in c["points"]]
    _csv(out / "curves.csv", ("curve", "kind") + keys, rows)
    _csv(out / "cusps.csv", ("kind",) + keys, [[c["kind"], *(c[k] for k in keys)]
                                               for c in result["cusps"]])
    _csv(out / "ends.csv", ("curve", "kind") + keys + ("reason",),
         [[e["curve"], e["kind"], *(e[k] for k in keys), e["reason"]] for e in result["ends"]])


def _csv(path: Path, header, rows) -> None:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([[f"{x:.12g}" if isinstance(x, float) else x for x in r] for r in rows])
    write_atomic(path, buf.getvalue())


def _sweep_command(args, params: Parameters, disc: Discretization) -> int:
    import json

    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    field_name, values = parse_sweep(args.sweep)
    if field_name == PARAMETERS[args.over][0]:
        raise ValueError(f"--sweep {args.sweep}: the swept parameter is --over itself")
    for value in values:                       # every task's parameters, checked up front
        params.replace(**{field_name: float(value)})
    Atlas.check(params, args.over, args.lower, args.upper, (args.depth_min, args.depth_max),
                args.seeds, tuple(args.kinds.split(",")))
    out = Path(args.out)
    tasks_dir = out / "tasks"
    defining = {k: v for k, v in vars(args).items()
                if k not in ("func", "json", "resume", "out")}
    meta_path = out / "sweep.json"
    error = None
    if rank == 0:
        tasks_dir.mkdir(parents=True, exist_ok=True)
        if args.resume and meta_path.exists():
            old = json.loads(meta_path.read_text())
            if old != json.loads(json.dumps(defining)):
                diff = ", ".join(f"{k} {old.get(k)!r} -> {defining.get(k)!r}"
                                 for k in sorted(set(old) | set(defining))
                                 if old.get(k) != defining.get(k))
                error = f"--resume with other arguments than the run in {out}: {diff}"
        elif args.resume:
            error = f"--resume: no sweep in {out} (sweep.json missing)"
        else:
            for f in tasks_dir.glob("*.json"):
                f.unlink()
        if error is None:
            write_atomic(meta_path, json.dumps(defining))
    error = comm.bcast(error, root=0)
    if error:                                  # reported once, by rank 0
        if rank == 0:
            raise ValueError(error)
        return 2
    names = [f"{field_name}={v:.10g}" for v in values]
    todo = comm.bcast([i for i, n in enumerate(names) if not (tasks_dir / f"{n}.json").exists()]
                      if rank == 0 else None, root=0)
    t0 = time.perf_counter()

    def run(i: int) -> None:
        start = time.perf_counter()
        record = {"value": float(values[i]), "parameter": field_name, "rank": rank}
        try:
            atlas = _atlas(params.replace(**{field_name: float(values[i])}), disc, args)
            record.update(_run_atlas(atlas, args, lambda s: None), status="done")
        except (ConvergenceError, ValueError) as err:
            record.update(status="failed", reason=str(err))
        record["task_time_s"] = time.perf_counter() - start
        write_atomic(tasks_dir / f"{names[i]}.json", json.dumps(record))
        done = sum(1 for _ in tasks_dir.glob("*.json"))
        print(f"granflow atlas: {names[i]} {record['status']} on rank {rank} in "
              f"{record['task_time_s']:.1f} s ({done}/{len(names)} tasks written, "
              f"{time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    try:
        distribute(CostlyEndFirst(todo), run, comm)
    except KeyboardInterrupt:
        kept = sum(1 for _ in tasks_dir.glob("*.json"))
        print(f"granflow atlas: interrupted on rank {rank}; {kept} of {len(names)} tasks kept "
              f"in {tasks_dir} (--resume continues)", file=sys.stderr)
        return 130
    if rank != 0:
        return 0
    records = [json.loads((tasks_dir / f"{n}.json").read_text()) for n in names]
    table = [dict(c, **{field_name: r["value"]}) for r in records if r["status"] == "done"
             for c in r["cusps"]]
    over = args.over
    keys = (field_name, "kind", over, "depth", "mdot", "holdup")
    _csv(out / "sweep_cusps.csv", keys, [[c[k] for k in keys] for c in table])
    sweep_plot(table, field_name, over, out / "sweep_cusps.png")
    summary = {"sweep": {"parameter": field_name, "values": values.tolist()},
               "ranks": size, "wall_time_s": time.perf_counter() - t0,
               "tasks": [{"value": r["value"], "status": r["status"], "rank": r["rank"],
                          "task_time_s": r["task_time_s"], "cusps": r.get("cusps", []),
                          "curves": len(r.get("curves", [])), "reason": r.get("reason")}
                         for r in records],
               "cusps": table, "out": str(out)}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{len(records)} atlases ({field_name} = {values[0]:g} ... {values[-1]:g}) on "
              f"{size} ranks in {summary['wall_time_s']:.1f} s; cusp table {out}/sweep_cusps.csv")
    failed = [r for r in records if r["status"] != "done"]
    for r in failed:
        print(f"granflow atlas: {field_name} = {r['value']:g} failed: {r['reason']}",
              file=sys.stderr)
    return 1 if failed else 0


# --- figures (matplotlib object interface) -------------------------------------------------------
STYLE = {"depth_fold": dict(color="k", ls="-", label="fold in h/d"),
         "mdot_extremum": dict(color="tab:blue", ls="--", label=r"$\dot m^*$ extremum"),
         "holdup_extremum": dict(color="tab:red", ls=":", label="hold-up extremum")}


def _parity(result: dict, kind: str, key: str, grid_x: np.ndarray, grid_y: np.ndarray
            ) -> np.ndarray:
    """1 where an odd number of the ``kind`` curves lie below (x, y) in the coordinate ``key``
    and one more above (between the two points of a pair: three states, or the unstable arc),
    else 0."""
    over = result["parameter"]
    count = np.zeros((len(grid_y), len(grid_x)))
    crossings = np.zeros(len(grid_x))
    for c in result["curves"]:
        if c["kind"] != kind:
            continue
        x = np.array([p[over] for p in c["points"]])
        y = np.array([p[key] for p in c["points"]])
        for i in range(len(x) - 1):
            lo, hi = sorted((x[i], x[i + 1]))
            cols = (grid_x >= lo) & (grid_x < hi)
            if not cols.any() or hi == lo:
                continue
            yc = y[i] + (grid_x[cols] - x[i]) * (y[i + 1] - y[i]) / (x[i + 1] - x[i])
            count[:, cols] += grid_y[:, None] > yc[None, :]
            crossings[cols] += 1
    return (count % 2) * (count < crossings[None, :])


def regime_map(result: dict, path: Path, title: str = "") -> None:
    """The regime map: h/d and mdot* against the parameter, the curves, the region of three
    steady states shaded, the bands where the branch is unstable with H fixed (between
    hold-up extrema) and with the feed fixed (between mdot* extrema) hatched, the cusps, the
    15 deg line of Fig 7 and the Table 3 point."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    over = result["parameter"]
    fig = Figure(figsize=(11, 5), layout="constrained")
    axes = fig.subplots(1, 2)
    lo, hi = result["range"]
    gx = np.linspace(lo, hi, 400)
    for ax, key, three in zip(axes, ("depth", "mdot"), ("depth_fold", "mdot_extremum")):
        values = [p[key] for c in result["curves"] for p in c["points"]]
        if values:
            top = max(values) * 1.05
            bottom = min(values) * 0.95
            gy = np.geomspace(bottom, top, 400) if key == "mdot" else np.linspace(bottom, top, 400)
            ax.contourf(gx, gy, _parity(result, three, key, gx, gy), levels=[0.5, 1.5],
                        colors=["0.85"])
            for kind, hatch in (("holdup_extremum", "////"), ("mdot_extremum", "\\\\\\\\")):
                ax.contourf(gx, gy, _parity(result, kind, key, gx, gy), levels=[0.5, 1.5],
                            colors="none", hatches=[hatch])
        for kind in KINDS:
            first = True
            for c in result["curves"]:
                if c["kind"] == kind:
                    ax.plot([p[over] for p in c["points"]], [p[key] for p in c["points"]],
                            **dict(STYLE[kind], label=STYLE[kind]["label"] if first else None))
                    first = False
        cusps = result["cusps"]
        if cusps:
            ax.plot([c[over] for c in cusps], [c[key] for c in cusps], "o", mfc="w", mec="m",
                    ms=7, label="cusp")
        if over == "theta" and lo <= FIG7_THETA <= hi:
            ax.axvline(FIG7_THETA, color="g", lw=0.8, label="15 deg (Fig 7)")
        if "table3" in result:
            t3 = result["table3"]
            ax.plot([t3["theta"]], [t3[key]], "*", color="g", ms=12, label="Table 3 (h/d 9.89)")
        ax.set_xlabel(f"{over} [deg]" if over in ("theta", "phi", "delta") else over)
        ax.set_ylabel("h/d" if key == "depth" else r"$\dot m^* = \dot m/\rho_p (g d^3)^{1/2}$")
        if key == "mdot":
            ax.set_yscale("log")
        ax.set_xlim(lo, hi)
    handles, labels = axes[0].get_legend_handles_labels()
    handles += [Patch(fc="0.85", label="three steady states (at that h/d; at that mdot*)"),
                Patch(fc="w", ec="k", hatch="////", label="unstable with H fixed"),
                Patch(fc="w", ec="k", hatch="\\\\\\\\", label="unstable with the feed fixed")]
    axes[0].legend(handles=handles, fontsize=7, loc="upper left")
    fig.suptitle(f"Regime atlas: {title}" if title else "Regime atlas")
    fig.savefig(path, dpi=130)


def sweep_plot(table: list[dict], field_name: str, over: str, path: Path) -> None:
    """Cusp positions (over and h/d) against the swept parameter, by kind."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, key in zip(axes, (over, "depth")):
        for kind in KINDS:
            rows = [c for c in table if c["kind"] == kind]
            if rows:
                ax.plot([c[field_name] for c in rows], [c[key] for c in rows], "o",
                        color=STYLE[kind]["color"], label=f"cusp of {STYLE[kind]['label']}")
        ax.set_xlabel(field_name)
        ax.set_ylabel({"theta": "theta [deg]", "depth": "h/d"}.get(key, key))
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Cusps against {field_name}")
    fig.savefig(path, dpi=120)
