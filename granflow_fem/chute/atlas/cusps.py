"""The cusps of the atlas: where a curve turns back in ``over``, two points of its kind merge
and the S-shape (or the pair of extrema) is born.

A turn is located from the pairs of curve points born there (:func:`cusp_at`), checked
independently on one-parameter branches in h/d on either side of it (:func:`verify`: a pair
on one side, none on the other, closing up towards it), kept as a cusp only where that check
confirms it on a smooth stretch of the curve inside the window (:func:`classify`; the other
turns are candidates, with the reason) and located again on finer meshes
(:func:`mesh_check`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator

import numpy as np

from ...core.errors import ConvergenceError
from ...discretize.model import Discretization
from ...solvers.continuation import Event, Point, StepControl
from ...solvers.extended import CurveContinuation
from ..regimes import KINDS, QUANTITY
from .systems import Curve, CurveSystems, finite

VERIFY = (2e-3, 0.6)      # a cusp is checked on branches at over -+ 2e-3 within h/d +- 0.6
VERIFY_FINE = (0.1, 3.0)  # ... in steps of 0.1 pair width out to 3 pair widths of the cusp
VERIFY_CLOSING = 4.0      # the pair's gap must shrink at least 4 times from delta to delta/4
PAIR = (1e-5, 1e-2, (1e-11, 1e-10, 1e-9), 40)  # the pairs a cusp is located from: at 1e-5
    # relative in over from it (and a quarter of that), its curvature from a probe step of
    # 1e-2, solved to the first of these tolerances reached in 40 Newton steps (the extended
    # Newton's floor grows with the mesh: at the flat cusp of docs/atlas.md 1e-11 is reached on
    # 800 cells, corrections stall near 1e-8 on 1600 and 3200; its h/d moves by 6e-8 relative)
JUMP = (1e-5, 8.0)        # the tangents either side of a turn from 1e-5 along the curve; where
                          # they differ by more than 8 deg the turn is a corner (the cos 0.99 of
                          # a corner the march is passed across, chute.atlas.tracing.CORNER)
CHECK = (1e-4, 12)        # a cusp is found again on another mesh from the curve's point at least
                          # 1e-4 of the range away, within 12 curve steps either way


def _values(p: Point) -> dict:
    """The depth, mdot* and hold-up of a point."""
    return {k: float(p.values[k]) for k in ("depth", "mdot", "holdup")}


def cusp_at(systems: CurveSystems, kind: str, turn: Point) -> dict:
    """The cusp at a turn of ``over`` on a ``kind`` curve (:func:`from_pairs`) with the
    ``tangent_jump`` there (:func:`tangent_jump`): a corner where it is large."""
    return dict(from_pairs(systems, kind, turn),
                tangent_jump=tangent_jump(systems.curves_of[kind], turn))


def from_pairs(systems: CurveSystems, kind: str, turn: Point) -> dict:
    """The cusp at a turn of ``over`` on a ``kind`` curve, from the pairs of curve points
    born there.  The turn is where d over/ds changes sign: over - over_c ~ a s^2 along the
    curve, so its h/d carries the noise of the curve's points in over divided by 2 a
    times the step (at 17.178 deg, docs/atlas.md: 4.8e-6 in h/d from 400 to 800 cells;
    from the pairs 4e-9).  At over_c + delta (the side of the pair) the curve has two
    points, reached by marching both ways from the turn and solved at that fixed over
    (regular there) to the tightest tolerance of PAIR[2] that Newton reaches; the mean of
    their h/d (mdot*, H) is the cusp's plus O(delta), and two offsets, delta = PAIR[0]
    |over_c| and delta / 4, extrapolate that away.  over_c is the turn's.

    Where a solve fails or the two points coincide: the turn's own values with
    ``pair_error``, why; where the march out to the pair stalls, also ``stall``: the
    ``arclength`` of its last point from the turn and the :func:`tangent_jump` across it
    (within twice the smallest step: above JUMP[1] a corner stopped it)."""
    cont = systems.curves_of[kind]
    reference, control = cont.sys.reference, cont.control
    tol, max_its = cont.sys.tol, cont.sys.max_its
    mu_c, keys = float(turn.X[-1]), ("depth", "mdot", "holdup")
    try:
        cont.control = StepControl(ds=PAIR[1], ds_min=PAIR[1] / 8, ds_max=PAIR[1])
        probe = next(iter(cont.march(turn, lambda p: True, max_points=1,
                                     include_start=False, events=False)))
        bend = (float(probe.X[-1]) - mu_c) / PAIR[1] ** 2      # a, in arclength
        if bend == 0.0:
            return dict(systems._row(turn), pair_error=f"{systems.over} does not bend there")
        delta = PAIR[0] * abs(mu_c)
        s = math.sqrt(delta / abs(bend))     # the arclength out to the pair at delta
        cont.control = StepControl(ds=s / 4, ds_min=s / 64, ds_max=s / 4)
        sides = []
        for way in (1.0, -1.0):              # along the curve past over_c + delta
            cont.sys.reference = reference
            pts = [turn]
            try:
                pts += cont.march(turn, lambda p: abs(float(p.X[-1]) - mu_c) >= delta,
                                  max_points=40, direction=way, include_start=False,
                                  events=False)
            except ConvergenceError as err:  # stalled: at a corner, or Newton failed
                return dict(systems._row(turn), pair_error=str(err), stall={
                    "arclength": float(abs(pts[-1].arclength - turn.arclength)),
                    "tangent_jump": tangent_jump(cont, pts[-1], 2 * cont.control.ds_min)})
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
                return dict(systems._row(turn), pair_error="both ways lead to the same point")
            means.append(np.array([0.5 * (pair[0].values[k] + pair[1].values[k])
                                   for k in keys]))
    except ConvergenceError as err:
        return dict(systems._row(turn), pair_error=str(err))
    except StopIteration:
        return dict(systems._row(turn), pair_error="the probe step did not converge")
    finally:
        cont.sys.reference, cont.control = reference, control
        cont.sys.tol, cont.sys.max_its = tol, max_its
    cusp = (4.0 * means[1] - means[0]) / 3.0
    return {systems.over: mu_c / systems.scale, **dict(zip(keys, map(float, cusp)))}


def tangent_jump(cont: CurveContinuation, p: Point, reach: float = JUMP[0]) -> float | None:
    """The angle (deg) between the curve's unit tangents from the matrices at p -+ reach t
    (t its tangent at p), in the weighted norm of its continuation: a smooth curve gives
    2 reach times its curvature, a corner within reach of p (a threshold of the friction law
    crossed at a quadrature point, docs/atlas.md) the angle its tangent turns by there.
    None if a tangent is not finite.  The kernel reference of ``cont`` is kept."""
    reference = cont.sys.reference
    try:
        before, after = (cont.tangent(p.X + side * reach * p.tangent, p.tangent)
                         for side in (-1.0, 1.0))
    finally:
        cont.sys.reference = reference
    if not (np.all(np.isfinite(before)) and np.all(np.isfinite(after))):
        return None
    cos = float(np.sum(cont.weight * before * after))
    return math.degrees(math.acos(min(max(cos, -1.0), 1.0)))


def nearest(atlas: CurveSystems, curves: list[Curve], point: dict) -> tuple[Curve, int]:
    """The curve of ``curves`` and the index of its point nearest ``point`` (in over and h/d)."""
    return min(((c, i) for c in curves for i in range(len(c.points))),
               key=lambda ci: abs(ci[0].points[ci[1]][atlas.over] - point[atlas.over])
               + abs(ci[0].points[ci[1]]["depth"] - point["depth"]) / (1 + point["depth"]))


def branch_starts(atlas: CurveSystems, curves: list[Curve], point: dict
                  ) -> list[tuple[CurveSystems, tuple, str]]:
    """Where to trace the one-parameter branches that check ``point`` (a cusp) from: the
    state of the nearest point of ``curves`` as (systems, (Y, kernel reference), mesh), first
    on ``atlas``, the plain mesh, and then, for a point of a fitted stretch, on its fitted mesh.

    A fitted state is carried to the plain mesh from the nearest point it can be carried
    from, stepping away from the cusp (at the cusp itself Newton at fixed ``over`` may
    have no solution on the other mesh).  The plain mesh comes first because a fitted mesh
    keeps a vertex on each yield surface of the state it was fitted to, and a branch
    through a window of h/d can pass where a locked part is born or vanishes, which it
    cannot follow (e = 0.9133, 40 cells: spurious folds, 5 against 1 where the plain mesh
    counts 3)."""
    curve, index = nearest(atlas, curves, point)
    owner, state = curve.owners[index], curve.states[index]
    if owner is atlas:
        return [(atlas, state, "plain")]
    starts = [(owner, state, "fitted")]
    order = sorted(range(max(index - CHECK[1], 0), min(index + CHECK[1] + 1,
                                                       len(curve.points))),
                   key=lambda k: abs(k - index))
    for k in order:
        try:
            carried = curve.owners[k]._carry(curve.kind, curve.states[k][0], atlas)
        except ConvergenceError:
            continue
        return [(atlas, (carried.X, atlas.curves_of[curve.kind].sys.reference.copy()),
                 "plain")] + starts
    return starts


def branch_near(atlas: CurveSystems, curves: list[Curve], point: dict, value: float,
                window: float, fine: float | None = None,
                start: tuple[CurveSystems, tuple, str] | None = None) -> dict[str, list[dict]]:
    """The folds and extrema (rows of depth, mdot, holdup) on the one-parameter
    branch at ``over`` = value, h/d within ``window`` of ``point``: traced both ways by
    plain continuation in h/d from the state of the nearest curve point (``start``, one of
    :func:`branch_starts`; default the first).  An independent check of a cusp: a pair on
    one side, none on the other.

    ``fine``: the arclength steps are at most ``fine`` within VERIFY_FINE[1] / VERIFY_FINE[0]
    times ``fine`` of the start (where a pair born at the cusp lies), so that no pair of
    folds or extrema narrower than a plain step is stepped over; the default steps beyond.
    Hold-up extrema (sign changes of dH/ds between points) are located like the others.
    """
    owner, state, _ = start or branch_starts(atlas, curves, point)[0]
    return _branch_from(owner, state, point, value, window, fine)


def _branch_from(systems: CurveSystems, state: tuple[np.ndarray, np.ndarray], point: dict,
                 value: float, window: float, fine: float | None) -> dict[str, list[dict]]:
    """:func:`branch_near` from a curve state (Y, kernel reference) of ``systems``."""
    Y, reference = state
    systems._set_over(value)
    lo, hi = point["depth"] - window, point["depth"] + window
    found: dict[str, list[dict]] = {k: [] for k in KINDS}
    # the branch point across the kernel direction from the curve state: regular at a fold
    b, cont = systems.base, systems.branch_cont
    t = reference / cont.weight
    b.arclength[:] = reference
    b.arclength_rhs = float(reference @ Y[:-1])
    b.solve(Y[:-1])
    X = b.get()
    start = Point(X, cont.tangent(X, t), 0.0, 0)
    k = systems.holdup_index
    plain = cont.control
    stages = [(plain, lambda p: False)]
    if fine is not None:
        radius = fine * VERIFY_FINE[1] / VERIFY_FINE[0]
        stages.insert(0, (StepControl(ds=fine, ds_min=1e-4 * fine, ds_max=fine),
                          lambda p: p.arclength - start.arclength > radius))
    try:
        for direction in (1.0, -1.0):
            prev, first = start, True
            for control, far in stages:
                cont.control = control
                last = prev
                for item in systems.chute.trace(
                        "depth", prev, lambda p: far(p) or not lo <= p.X[-1] <= hi,
                        direction=direction if first else 1.0, include_start=False):
                    finite(item.point if isinstance(item, Event) else item)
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
        systems._set_over(value)
    return found


def verify_offset(atlas: CurveSystems, curves: list[Curve], cusp: dict, window: float,
                  delta: float) -> tuple[float, float | None]:
    """The offset from the cusp at which to count, at most ``delta``, and the expected
    arclength width of the pair there, from the curve points next to the cusp: near it
    over - over_c ~ sigma^2 and h/d - h/d_c ~ sigma (sigma the arclength from the cusp),
    so the pair at over_c + delta spans about window / 2 in h/d at the offset chosen (a
    cusp flat in over needs a small one) and lies 2 sigma(delta) apart.  No solve at fixed
    over (ill-conditioned exactly where the curve is flat in over)."""
    curve, i = nearest(atlas, curves, cusp)
    Xc = curve.states[i][0][:-1]
    norm = curve.owners[i].branch_cont.norm
    sides = []
    for j in (i - 1, i + 1):
        if 0 <= j < len(curve.points) and curve.owners[j] is curve.owners[i]:
            p = curve.points[j]
            dmu = abs(p[atlas.over] - cusp[atlas.over])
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


def verify(atlas: CurveSystems, curves: list[Curve], cusp: dict, kind: str,
           delta: float = VERIFY[0], window: float = VERIFY[1]) -> dict:
    """Check a cusp on one-parameter branches in h/d near it (plain continuation, not the
    extended system that found it).

    ``verify_mesh``: "plain", or "fitted" where the branches on the plain mesh failed
    (:func:`branch_starts`).  ``branch_counts``: the points of ``kind`` within h/d +-
    window of the cusp on the branches at over = cusp -+ ``delta``; ``verified``: they
    differ by two (a pair is born at the cusp) and the pair closes up towards the cusp: on
    the branch at a quarter of the offset the gap of the kind's quantity (h/d, mdot* or H)
    between the two points of the pair (the two closest in h/d) is ``closing`` times smaller
    (4^(3/2) = 8 at a cusp; below VERIFY_CLOSING the cusp is not verified).  None (with
    ``verify_error``) if a branch failed.

    The offset (at most ``delta``) and the step come from the curve (:func:`verify_offset`),
    the counts and gaps from the branches alone, which take steps of VERIFY_FINE[0] times
    the expected pair width near the cusp state (``fine`` of :func:`branch_near`): a pair
    narrower than a plain continuation step is not stepped over.
    """
    value = cusp[atlas.over]
    delta, width = verify_offset(atlas, curves, cusp, window, delta)
    fine = None if width is None else VERIFY_FINE[0] * width
    out: dict = {"delta": delta, "pair_width": width, "branch_counts": None}
    key = QUANTITY[kind]

    def gap(rows: list[dict]) -> float:
        pairs = sorted((abs(a["depth"] - b["depth"]), abs(a[key] - b[key]))
                       for i, a in enumerate(rows) for b in rows[i + 1:])
        return pairs[0][1] if pairs else math.nan

    starts = branch_starts(atlas, curves, cusp)
    for n, start in enumerate(starts):      # the plain mesh; a fitted one if that fails
        out["verify_mesh"] = start[2]
        try:
            found = [branch_near(atlas, curves, cusp, value + d, window, fine, start)[kind]
                     for d in (-delta, delta)]
            out["branch_counts"] = counts = [len(f) for f in found]
            if abs(counts[0] - counts[1]) != 2:
                return dict(out, verified=False)
            side = 1 if counts[1] > counts[0] else 0
            closer = branch_near(atlas, curves, cusp, value + (2 * side - 1) * delta / 4,
                                 window, None if fine is None else fine / 2, start)[kind]
            break
        except ConvergenceError as err:
            if n == len(starts) - 1:
                return dict(out, verified=None, verify_error=str(err))
    wide, narrow = gap(found[side]), gap(closer)
    closing = wide / narrow if narrow > 0 else math.nan
    out["closing"] = closing if math.isfinite(closing) else None
    return dict(out, verified=bool(math.isfinite(closing) and closing >= VERIFY_CLOSING))


def classify(atlas: CurveSystems, curves: list[Curve], turn: dict, kind: str,
             check: bool = True) -> tuple[dict, str | None]:
    """A turn of a ``kind`` curve (a row of :func:`cusp_at`) with its check (:func:`verify`)
    and None if it is a cusp, else why it is only a candidate.

    A cusp: the one-parameter branches confirm the pair born at the turn (``verified``).  The
    curve itself may have a corner there (on a coarse plain mesh a cusp of the curve on a
    fitted one can sit at a corner: e = 0.9133, 40 cells, 15.4373 deg: ``tangent_jump`` 27
    deg, counts [1, 3], ``closing`` 8.2).  A candidate: a turn whose counting window (h/d
    -+ VERIFY[1], over -+ VERIFY[0]) reaches out of the atlas's window or range (the states
    counted there are out of reach; not checked), or a turn the branches do not confirm,
    with what they found, after the corner of the curve at the turn (``tangent_jump`` above
    JUMP[1]) or the one the march out to its pair stalled at (``stall``, see
    :func:`from_pairs`) where there is one.  ``check`` False: no branch is traced (an
    interrupted run) and no turn is a cusp."""
    lo, hi = atlas.depth_range
    value, depth = turn[atlas.over], turn["depth"]
    if depth - VERIFY[1] < lo or depth + VERIFY[1] > hi:
        return turn, (f"at the edge of the window: h/d {depth:.4g} within {VERIFY[1]:g} (the "
                      f"counting window) of the window [{lo:g}, {hi:g}]")
    if value - VERIFY[0] < atlas.lower or value + VERIFY[0] > atlas.upper:
        return turn, (f"at the edge of the range: {atlas.over} {value:.6g} within "
                      f"{VERIFY[0]:g} of [{atlas.lower:g}, {atlas.upper:g}]")
    if not check:
        return turn, "not checked on one-parameter branches"
    checked = dict(turn, **verify(atlas, curves, turn, kind))
    if checked["verified"]:
        return checked, None
    if checked["verified"] is None:
        found = f"a check branch failed: {checked['verify_error']}"
    elif abs(checked["branch_counts"][0] - checked["branch_counts"][1]) != 2:
        found = f"branch counts do not change by two: {checked['branch_counts']}"
    else:
        closing = checked["closing"]        # None: no pair left on the closer branch
        found = (f"the pair does not close up like a cusp's: closing "
                 f"{'undetermined' if closing is None else format(closing, '.3g')} "
                 f"(8 at a cusp, at least {VERIFY_CLOSING:g})")
    jump, stall = turn.get("tangent_jump"), turn.get("stall")
    if jump is not None and jump > JUMP[1]:
        found = f"corner of the friction law at the turn: tangents differ by {jump:.1f} deg; " \
            + found
    elif stall and stall["tangent_jump"] is not None:
        where = f"{stall['arclength']:.2g} along the curve from the turn" \
            if stall["arclength"] > 0 else "at the turn"
        found = (f"corner of the friction law {where}: tangents differ by "
                 f"{stall['tangent_jump']:.1f} deg; {found}" if stall["tangent_jump"] > JUMP[1]
                 else f"the march out to the pair stalls {where} (tangents differ by "
                 f"{stall['tangent_jump']:.1f} deg there); {found}")
    return checked, found


def cusp_on(atlas: CurveSystems, curve: Curve, cusp: dict, disc: Discretization, fit: bool,
            plain: CurveSystems | None = None) -> dict:
    """``cusp`` of ``curve`` located again on the mesh ``disc``, with a vertex on the yield
    surface of the locked plug if ``fit`` (:func:`granflow_fem.chute.refine.fitted`; ValueError if the state
    has no single yield surface): the state of the curve's point next to the cusp is
    carried to that mesh and solved onto its curve there at the point's ``over`` (the first
    point CHECK[0] of the range away from the cusp: closer, ``over`` is near its turn and
    Newton at fixed ``over`` fails), and that curve is marched towards the cusp (CHECK[1]
    steps; the other way if that finds none) to its turn in ``over``, which is returned
    (ConvergenceError if there is none).  ``plain``: systems on ``disc`` to reuse when not
    ``fit``."""
    i = min(range(len(curve.points)), key=lambda k: abs(curve.points[k][atlas.over] -
            cusp[atlas.over]) + abs(curve.points[k]["depth"] - cusp["depth"]))
    way = -1 if i > 0 else 1
    j = i + way
    while 0 < j < len(curve.points) - 1 and abs(curve.points[j][atlas.over] - cusp[atlas.over]) \
            < CHECK[0] * (atlas.upper - atlas.lower):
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
                return cusp_at(other, curve.kind, item.point)
    raise ConvergenceError(f"no turn in {atlas.over} within {CHECK[1]} steps")


def mesh_check(atlas: CurveSystems, found: list[tuple[Curve, dict]], cells: int,
               report: Callable[[str], None] = lambda s: None) -> Iterator[dict]:
    """Per cusp of ``found`` (its curve and row, in the order of ``Atlas.result``'s ``cusps``,
    one at a time) its location
    on ``cells`` and 2 ``cells`` cells (same elements; vertices on the yield surfaces where the
    state has them) and the relative changes of ``over``, h/d and mdot* between the two: the
    mesh error of the cusp on the coarser of the two meshes.  The plain systems of the two
    meshes are built once and serve every cusp."""
    meshes = [dataclasses.replace(atlas.chute.model.disc, cells=n) for n in (cells, 2 * cells)]
    plain: dict[Discretization, CurveSystems] = {}
    done = 0
    for curve, cusp in found:
        done += 1
        report(f"mesh check of cusp {done}: {curve.kind} at {atlas.over} "
               f"{cusp[atlas.over]:.6g}, on {cells} and {2 * cells} cells")
        fit, rows = True, []
        try:
            for mesh in meshes:
                if fit:
                    try:
                        rows.append(cusp_on(atlas, curve, cusp, mesh, True))
                        continue
                    except ValueError:  # no yield surface to fit: plain meshes
                        fit = False
                if mesh not in plain:
                    plain[mesh] = atlas._on(mesh, False)
                rows.append(cusp_on(atlas, curve, cusp, mesh, False, plain[mesh]))
        except ConvergenceError as err:
            yield {"cells": [cells, 2 * cells], "fitted": fit, "error": str(err)}
            continue
        keys = (atlas.over, "depth", "mdot")
        yield {"cells": [cells, 2 * cells], "fitted": fit,
               **{k: [r[k] for r in rows] for k in keys},
               "change": {k: abs(rows[0][k] - rows[1][k]) / abs(rows[1][k])
                          for k in keys}}

