"""Tracing one curve of the atlas: pseudo-arclength continuation of its extended system both
ways from a start point, to its ends, across corners, onto meshes fitted to the yield surfaces
of its states and back.

A curve ends where ``over`` leaves the range, the state leaves reach (h/d outside the depth
window), the layer locks or stops (nu -> nu0, mdot* -> 0, T* -> 0), it closes on itself, it runs
into a curve traced before, or the continuation stalls (a singular point of the branch, e.g.
where a piece of the solution set pinches off, or a run of corners); the end says which.  A
corner, where a constitutive threshold crossed at a quadrature point turns the tangent
abruptly, is passed from the tangent just beyond it.  Each turn of ``over`` on the way is a cusp,
located by :func:`granflow_fem.chute.atlas.cusps.cusp_at`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ...core.errors import ConvergenceError
from ...solvers.continuation import Event, Point, StepControl
from ...solvers.extended import CurveContinuation
from ..refine import yield_fit
from .cusps import cusp_at
from .systems import FIT_GAP, Curve, CurveSystems

MAX_CURVE_POINTS = 600
CREEP = (40, 0.1)         # a curve whose last 40 steps add up to less than 0.1 has stalled
CORNER = (1e-4, 1e-3, 0.99)  # probe, step across, |cos| of the tangents' angle at a corner
MAX_CORNERS = 10          # corners passed per direction of a curve
REFIT_PAUSE = 10          # points on the plain mesh before fitting is tried again after a failure
MEET = 5e-4               # a curve runs into another where their states agree to this (the
                          # same curve on two fitted meshes: within 1.6e-4; the two sides of a
                          # cusp one step from it: 1.2e-3 apart)


def trace(home: CurveSystems, kind: str, start: Point, traced: list[Curve], fitting: bool,
          report: Callable[[str], None] = lambda s: None) -> Curve:
    """The curve of ``kind`` through ``start`` (a point of ``home``'s systems, on the atlas's
    plain mesh) continued both ways until its ends, across the corners where it stalls
    (:func:`_corner`, at most MAX_CORNERS per direction); it ends where it runs into one of
    ``traced`` (:func:`_meets`).  With ``fitting`` it is traced on copies of the mesh with
    vertices on the yield surfaces of its states (``CurveSystems._carry``): from the start, and
    again from each point where a yield surface has moved far from its vertex or yield
    surfaces appear (:func:`_refit_due`); on the plain mesh where there is none."""
    disc = home.chute.model.disc
    begin = home
    if fitting:
        try:
            home._load(start.X)
            fitted = home._on(disc, True)
            start, begin = home._carry(kind, start.X, fitted), fitted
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
        systems = begin
        cont = systems.curves_of[kind]
        cont.sys.reference = start_reference
        pts: list[Point] = []
        refs: list[np.ndarray] = []
        owners: list[CurveSystems] = []

        def keep(p: Point) -> None:
            pts.append(p)
            refs.append(cont.sys.reference)
            owners.append(systems)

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
                        cusps.append(cusp_at(systems, kind, item.point))
                        keep(item.point)
                        continue
                    if pts and systems is begin and owners[-1] is begin and len(pts) > 4 \
                            and _closes(begin, start, pts[-1], item):
                        closed, end = True, "closed curve: it returns to its start"
                        break
                    reason = systems._leaves(item)
                    if reason:
                        keep(systems._clip(cont, pts[-1] if pts else leg_start, item, reason))
                        end = reason
                        break
                    keep(item)
                    joined = _meets(home, traced, kind, systems._row(item))
                    if joined is not None:
                        end = (f"runs into curve {joined} (the same curve, traced from "
                               "another seed)")
                        break
                    if fitting and len(pts) >= fit_from and _refit_due(systems):
                        refit = item
                        break
                    if _creeps(pts[leg:]):
                        stalled = (f"continuation creeps ({CREEP[0]} steps of arclength "
                                   f"below {CREEP[1]:g})")
                        creeping = True
                        break
                    report(f"{kind}: {len(pts)} points, {home.over} = "
                           f"{item.values[home.over]:.5g}, h/d = {item.values['depth']:.4f}")
                else:
                    end = f"stopped after {MAX_CURVE_POINTS} points"
            except ConvergenceError as err:
                stalled = str(err)
            if refit is not None:             # the same point on a mesh fitted anew
                # the way the march went (h/d, over): its last step
                way = refit.X[-2:] - (pts[-2] if len(pts) > 1 else leg_start).X[-2:]
                # hold what changes most along the curve here: h/d, or over (relative to
                # the windows)
                hold_depth = abs(way[0]) / (home.depth_range[1] - home.depth_range[0]) > \
                    abs(way[1]) / (home.scale * (home.upper - home.lower))
                try:
                    carried = None
                    for fit in (True, False):   # the plain mesh if no yield surface is left
                        try:
                            systems._load(refit.X)
                            other = systems._on(disc, True) if fit else home
                            carried = other, systems._carry(kind, refit.X, other, hold_depth)
                            break
                        except (ValueError, ConvergenceError) as err:
                            failure = err
                            fit_from = len(pts) + REFIT_PAUSE
                    if carried is None:
                        raise ConvergenceError(str(failure))
                except ConvergenceError as err:
                    end = f"no state on a mesh fitted anew or the plain one there: {err}"
                    break
                systems, leg_start = carried
                cont = systems.curves_of[kind]
                leg_direction = 1.0 if float(leg_start.tangent[-2:] @ way) >= 0 else -1.0
                leg, first = len(pts), False
                keep(leg_start)
                continue
            if stalled is None:
                break
            # a stuck march may sit at a corner; a creeping one is in a run of them, where
            # passing one corner only leads to the next
            turn = _corner(systems, cont, pts[-1]) \
                if pts and not creeping and passed < MAX_CORNERS else None
            if turn is None:
                why = _stall_reason(cont, pts[-1] if pts else leg_start, creeping)
                end = f"{stalled}: {why}"
                break
            point, turns = turn
            corners.append(dict(systems._row(pts[-1]), turns=turns))
            passed += 1
            keep(point)
            leg, leg_start, leg_direction, first = len(pts) - 1, point, 1.0, False
        if not pts:
            pts, refs, owners = [start], [start_reference], [begin]
        halves.append(list(zip(pts, refs, owners)))
        ends.append(dict(home._row(pts[-1]), reason=end))
    both = halves[0] if len(halves) == 1 else halves[1][::-1] + halves[0]
    return Curve(kind, [home._row(p) for p, _, _ in both], cusps, ends,
                 [(p.X, r) for p, r, _ in both], corners, [a for _, _, a in both])


def _meets(home: CurveSystems, traced: list[Curve], kind: str, row: dict) -> int | None:
    """The index of the curve of ``kind`` in ``traced`` whose polyline passes within MEET of
    ``row`` in ``over`` (relative to the range), h/d, mdot* and H (relative), or None.  A
    curve that stopped short of a seed lying on its continuation (a failed refit, a
    corner) is met again by the curve traced from that seed, which would otherwise retrace
    it."""
    keys = (home.over, "depth", "mdot", "holdup")
    here = np.array([row[q] for q in keys])
    scale = np.array([home.upper - home.lower, *(1.0 + np.abs(here[1:]))])
    here = here / scale
    for k, curve in enumerate(traced):
        if curve.kind != kind or len(curve.points) < 2:
            continue
        pts = np.array([[p[q] for q in keys] for p in curve.points]) / scale
        a, d = pts[:-1], np.diff(pts, axis=0)
        length2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
        s = np.clip(np.sum((here - a) * d, axis=1) / length2, 0.0, 1.0)
        if np.min(np.linalg.norm(a + s[:, None] * d - here, axis=1)) <= MEET:
            return k
    return None


def _closes(systems: CurveSystems, start: Point, a: Point, b: Point) -> bool:
    """The step a -> b passes within a tenth of its length of ``start``."""
    w = systems.curves_of["depth_fold"].weight
    d, r = b.X - a.X, start.X - a.X
    length2 = float(np.sum(w * d * d))
    s = min(max(float(np.sum(w * d * r)) / length2, 0.0), 1.0) if length2 > 0 else 0.0
    gap = r - s * d
    return float(np.sum(w * gap * gap)) <= 0.01 * length2


def _creeps(pts: list[Point]) -> bool:
    """The march has stalled: its last CREEP[0] steps add up to less than CREEP[1]."""
    count, small = CREEP
    return len(pts) > count and pts[-1].arclength - pts[-count - 1].arclength < small


def _refit_due(systems: CurveSystems) -> bool:
    """True if the mesh of ``systems`` should be fitted anew at its current state: on a
    fitted mesh a yield surface has moved far from its vertex (a segment of the map
    stretched or compressed more than 3 times) or two of them have come within FIT_GAP[0]
    cells (a locked part or shear band about to vanish, where the fitted map degenerates);
    on the plain mesh the state has yield surfaces at least FIT_GAP[1] cells apart."""
    m = systems.chute.model
    stretch = m.stretches()
    if not len(stretch):
        try:
            yield_fit(systems.chute, gap=FIT_GAP[1])
            return True
        except ValueError:
            return False
    cells = np.diff([0, *m.yield_vertices, m.disc.cells]) * stretch   # segments, in cells
    return bool(np.any((stretch < 1 / 3) | (stretch > 3.0))
                or np.any(cells[1:-1] < FIT_GAP[0]))


def _one_sided(cont: CurveContinuation, p: Point, side: float) -> np.ndarray:
    """The curve's tangent from the matrix at p + side * CORNER[0] * t (p's tangent t),
    oriented along t: the direction of the curve just beyond (side 1) or before (-1) p."""
    reference = cont.sys.reference
    try:
        return cont.tangent(p.X + side * CORNER[0] * p.tangent, p.tangent)
    finally:
        cont.sys.reference = reference


def _corner(systems: CurveSystems, cont: CurveContinuation, p: Point) -> tuple[Point, bool] | None:
    """The curve continued beyond a corner at its last point ``p``, where the march
    stalls: the matrix, hence the tangent, changes abruptly across it (a constitutive
    threshold crossed at a quadrature point; docs/atlas.md), so no smooth predictor
    reaches the other side.  The tangent from the matrix just beyond (either sign, but not
    back along the curve) is the predictor of a short step (CORNER[1]); None if p is no
    corner (the tangents before and after agree) or neither step converges.  ``turns``:
    the curve reverses in over there (a pair is born at the corner)."""
    try:
        after = _one_sided(cont, p, 1.0)
        before = _one_sided(cont, p, -1.0)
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
                for q in cont.march(Point(p.X, t, p.arclength, 0, p.values), lambda q: True,
                                    max_points=1, include_start=False, events=False):
                    if systems._leaves(q) is None:
                        return q, bool(t[-1] * p.tangent[-1] < 0)
            except ConvergenceError:
                continue
    finally:
        cont.control = plain
    return None


def _stall_reason(cont: CurveContinuation, p: Point, creeps: bool) -> str:
    """Why the curve stops at ``p``: a corner it cannot pass, many closely spaced corners
    (``creeps``: the march still advances, in tiny steps), or a singular point."""
    try:
        before, after = (_one_sided(cont, p, side) for side in (-1.0, 1.0))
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
