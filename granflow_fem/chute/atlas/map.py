"""The atlas: seeds on one-parameter branches across the range, a curve traced from every seed
not yet on a curve of its kind, and the cusps on the curves (see the package's docstring)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator

import numpy as np

from ...core.errors import ConvergenceError
from ...core.parameters import CONTINUATION, Parameters
from ...discretize.model import Discretization
from ...physics.closures import LUN_JOHNSON_JACKSON, ClosureSet
from ...solvers.continuation import Event, Point
from ..regimes import KINDS, OVER
from ..steady import SteadyStates
from .cusps import VERIFY, classify, cusp_on, mesh_check, nearest, verify
from .systems import Curve, CurveSystems, finite
from .tracing import trace

SEED_SHIFTS = np.array([0.0, 1e-3, -1e-3])   # tries of a seed branch, in units of the range
SAME_TURN = 1e-7          # two turns of a kind this close (relative, in over and h/d) are one


class Atlas(CurveSystems):
    """The curves of one chute configuration over ``over`` in [lower, upper], traced in the
    systems of its plain mesh (and of fitted copies of it, with ``fit``).

    Args:
        params, disc: the chute (``over`` is overridden along the curves).
        over: the second parameter, one of OVER (angles in degrees).
        depth_range: the window of h/d the atlas covers (seed branches run over it).
        seeds: number of one-parameter branches that seed the curves.
        kinds: the kinds of curves traced (default all of KINDS).
        chute: the chute of params and disc to use (default a new one).
        fit: trace each curve whose start state has yield surfaces on a copy of the mesh with
            vertices on them (:func:`granflow_fem.chute.refine.fitted`): no corners where they cross quadrature
            points, and cusps that converge at the elements' order.
        closures: the closure set of the chute (that of ``chute`` if given).
        trace_cells: trace the curves, seed them and check the cusps on a mesh of this many
            cells (the elements and grading of ``disc``), and solve every cusp, section and
            end again on ``disc`` (:meth:`on_fine`): the reported numbers are those of
            ``disc``, the curves' points those of the coarse mesh (``trace_mesh`` of the
            result).  None: everything on ``disc``.
    """

    def __init__(self, params: Parameters, disc: Discretization, over: str, lower: float,
                 upper: float, depth_range: tuple[float, float] = (1.0, 40.0), seeds: int = 8,
                 kinds: tuple[str, ...] = KINDS, chute: SteadyStates | None = None,
                 fit: bool = False, closures: ClosureSet = LUN_JOHNSON_JACKSON,
                 trace_cells: int | None = None) -> None:
        self.check(params, over, lower, upper, depth_range, seeds, kinds)
        self.kinds = tuple(kinds)
        self.nseeds = seeds
        self.disc = disc
        trace = disc if trace_cells is None else dataclasses.replace(disc, cells=trace_cells)
        super().__init__(params, over, lower, upper, depth_range,
                         chute or SteadyStates(params, trace, closures=closures))
        self._fine: CurveSystems | None = None
        self.fit = fit
        self.curves: list[Curve] = []
        self.confirmed: list[tuple[Curve, dict]] = []  # the cusps of the last result
        self.seed_failures: list[dict] = []

    @staticmethod
    def check(params: Parameters, over: str, lower: float, upper: float,
              depth_range: tuple[float, float], seeds: int, kinds: tuple[str, ...]) -> None:
        """ValueError naming the first bad argument of an Atlas."""
        if over not in OVER:
            raise ValueError(f"unknown atlas parameter {over!r}; one of {list(OVER)}")
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise ValueError(f"need finite from < to, got from = {lower}, to = {upper}")
        for bound in (lower, upper):
            CONTINUATION[over].at(params, bound)
        if not (0 < depth_range[0] < depth_range[1]):
            raise ValueError(f"need 0 < depth-min < depth-max, got {depth_range}")
        if seeds < 1:
            raise ValueError(f"seeds = {seeds} must be at least 1")
        if not kinds or set(kinds) - set(KINDS):
            raise ValueError(f"kinds {list(kinds)}: choose from {list(KINDS)}")

    @property
    def fine(self) -> CurveSystems:
        """The systems of the reported mesh ``disc``: the atlas's own, or (``trace_cells``)
        those of ``disc``, built at the first call."""
        if self.chute.model.disc == self.disc:
            return self
        if self._fine is None:
            self._fine = self._on(self.disc, False)
        return self._fine

    def _fine_row(self, kind: str, owner: CurveSystems, Y: np.ndarray, row: dict,
                  hold_depth: bool = False) -> dict:
        """``row``, a point of a ``kind`` curve with the state Y in ``owner``'s systems, solved
        again on the reported mesh at its ``over`` (with ``hold_depth`` at its h/d, and where
        that fails at its ``over``: ``CurveSystems._carry``): its values there, those of the
        trace mesh under ``coarse``; where that fails the trace mesh's, with ``fine_error``.
        ``row`` itself where the curves are traced on ``disc``."""
        if self.fine is self:
            return row
        coarse = {k: row[k] for k in (self.over, "depth", "mdot", "holdup")}
        for hold in dict.fromkeys((hold_depth, False)):
            try:
                p = owner._carry(kind, Y, self.fine, hold)
                return dict(row, **self.fine._row(p), coarse=coarse)
            except ConvergenceError as err:
                error = str(err)
        return dict(row, coarse=coarse, fine_error=error)

    def _fine_end(self, curve: Curve, end: dict, at: int) -> dict:
        """An end of ``curve`` (its point ``at``) on the reported mesh: at the same ``over``
        where it is on the range's boundary, else at the same h/d (the window's edge, or
        where the march stopped)."""
        inside = self.lower < end[self.over] < self.upper
        return self._fine_row(curve.kind, curve.owners[at], curve.states[at][0], end, inside)

    def _fine_cusp(self, curve: Curve, row: dict) -> dict:
        """A cusp of ``curve`` located again on the reported mesh (:func:`cusps.cusp_on`,
        from the curve's point next to it), the trace mesh's values under ``coarse``; where
        that fails the trace mesh's, with ``fine_error``."""
        if self.fine is self:
            return row
        keys = (self.over, "depth", "mdot", "holdup")
        coarse = {k: row[k] for k in keys}
        try:
            there = cusp_on(self, curve, row, self.disc, False, self.fine)
        except ConvergenceError as err:
            return dict(row, coarse=coarse, fine_error=str(err))
        out = dict(row, **{k: there[k] for k in keys}, coarse=coarse)
        if "pair_error" in there:
            out["fine_error"] = f"its turn's own values there: {there['pair_error']}"
        return out

    # --- seeds ------------------------------------------------------------------------------
    def seed_values(self) -> np.ndarray:
        """The values of ``over`` the seed branches run at: ``seeds`` spread evenly inside the
        range (its middle for one)."""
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
                finite(item.point if isinstance(item, Event) else item)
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

    def trace(self, kind: str, start: Point, report: Callable[[str], None] = lambda s: None
              ) -> Curve:
        """The curve of ``kind`` through ``start`` (:func:`tracing.trace`), added to the
        curves."""
        curve = trace(self, kind, start, self.curves, self.fit, report)
        self.curves.append(curve)
        return curve

    def section(self, curve: Curve, value: float) -> list[dict]:
        """The curve's points at ``over`` = value exactly (one per crossing), on the reported
        mesh (:meth:`_fine_row`; a crossing of the trace mesh's curve where the fine mesh's
        has no point is left out)."""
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
                on = self._solve_on(curve, near, value)
            except ConvergenceError:
                continue
            row = self._fine_row(curve.kind, curve.owners[near], on.X, self._row(on))
            if "fine_error" not in row:       # no point of the fine mesh's curve there
                out.append(dict(row, kind=curve.kind))
        return out

    # --- cusps --------------------------------------------------------------------------------
    def nearest(self, point: dict) -> tuple[Curve, int]:
        """The curve and index of the stored point nearest ``point`` (:func:`cusps.nearest`)."""
        return nearest(self, self.curves, point)

    def verify(self, cusp: dict, kind: str, delta: float = VERIFY[0], window: float = VERIFY[1]
               ) -> dict:
        """The check of ``cusp`` on one-parameter branches near it (:func:`cusps.verify`)."""
        return verify(self, self.curves, cusp, kind, delta, window)

    def classify(self, verify: bool) -> tuple[list[dict], list[dict]]:
        """The turns of every curve in ``over``, as cusps and candidates (each with ``kind``
        and ``curve``, a candidate with its ``reason``: :func:`cusps.classify`); the cusps
        with their curves are kept for :meth:`mesh_check`.  A turn that repeats one classified
        before (SAME_TURN: the same piece of a curve traced again, back and forth among
        corners or from another seed) is left out."""
        self.confirmed, candidates = [], []
        seen: list[tuple[str, float, float]] = []
        for i, curve in enumerate(self.curves):
            for turn in curve.cusps:
                here = (curve.kind, turn[self.over], turn["depth"])
                if any(k == here[0] and abs(v - here[1]) <= SAME_TURN * abs(here[1])
                       and abs(d - here[2]) <= SAME_TURN * abs(here[2]) for k, v, d in seen):
                    continue
                seen.append(here)
                row, reason = classify(self, self.curves, turn, curve.kind, verify)
                row = dict(row, kind=curve.kind, curve=i)
                if reason is None:
                    self.confirmed.append((curve, self._fine_cusp(curve, row)))
                else:
                    candidates.append(dict(row, reason=reason))
        return [row for _, row in self.confirmed], candidates

    def mesh_check(self, cells: int, report: Callable[[str], None] = lambda s: None
                   ) -> Iterator[dict]:
        """Every cusp of the last verified result located again on ``cells`` and 2 ``cells``
        cells (:func:`cusps.mesh_check`)."""
        return mesh_check(self, self.confirmed, cells, report)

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
        """The curves traced so far, their cusps and the other turns in ``over``
        (``candidates``; without ``verify`` every turn, as none is checked on one-parameter
        branches: :meth:`classify`) and ends (JSON-ready)."""
        checked, candidates = self.classify(verify)
        ends = [dict(self._fine_end(curve, e, at) if verify else e, kind=curve.kind, curve=i)
                for i, curve in enumerate(self.curves)
                for e, at in zip(curve.ends, (-1, 0))]   # the ends of the march forward, back
        trace = self.chute.model.disc
        return {"parameter": self.over, "range": [self.lower, self.upper],
                "trace_mesh": {"cells": trace.cells, "degree": trace.degree},
                "depth_range": list(self.depth_range),
                "closures": self.chute.closures.metadata(),
                "curves": [{"kind": c.kind, "points": c.points} for c in self.curves],
                "cusps": checked, "candidates": candidates, "ends": ends,
                "seed_failures": self.seed_failures,
                "corners": [dict(c, kind=curve.kind, curve=i) for i, curve in
                            enumerate(self.curves) for c in curve.corners]}

