"""Branches as a user asks for them: the items of :meth:`SteadyStates.branch` sorted into points
and events with each point's stability, a branch traced as a run that checkpoints, resumes and
meets a tolerance (:func:`run_branch`), and traced branches with the paper's numbered points."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from petsc4py import PETSc

from ..core.errors import ConvergenceError, NoSteadyState
from ..core.parameters import CONTINUATION, Parameters
from ..core.signals import deferred_interrupt
from ..discretize.model import TOL_CELLS, Discretization
from ..physics.closures import LUN_JOHNSON_JACKSON, ClosureSet
from ..solvers.continuation import Event, Point, save_checkpoint
from ..solvers.stability import verdict
from .metadata import run_metadata
from .refine import BranchMarks, branch_change, refine
from .steady import SteadyStates
from .transient import Transient, growth_rate



# --- branches ---------------------------------------------------------------------------------
class BranchRecorder:
    """The consumer of :meth:`granflow_fem.chute.SteadyStates.branch` items.

    ``add(item)`` returns the values of a point (its evaluate() values, plus growth_rate and
    stable when a ``growth`` function is given) or None for an event, which is kept in
    ``events``: a dict with kind ("fold", "max", "min", "asymptote", "end"), name, index (the
    point after which it lies), message and extrapolated values (ends), and the values there.

    Args:
        growth: X -> {"growth_rate": ..., "stable": ...} of a point (see :func:`branch_growth`).
        events, points: the state of an earlier run that is continued (``--resume``).
        on_point(values, item): called with each point as it is counted, in one section of
            :func:`~granflow_fem.core.signals.deferred_interrupt` with the counting; a point
            it does not take (an exception) is not counted: the points counted, and so an
            interrupt's checkpoint, are the rows a consumer wrote.

    Attributes:
        points: points added; last: the latest point (a continuation Point); end: the message
        of an end event, None while the branch goes on.
    """

    def __init__(self, growth: Callable[[np.ndarray], dict] | None = None,
                 events: list[dict] | None = None, points: int = 0,
                 on_point: Callable[[dict, Point], None] | None = None) -> None:
        self.growth, self.events, self.points = growth, list(events or []), points
        self.on_point = on_point
        self.last = None
        self.end: str | None = None

    def add(self, item) -> dict | None:
        if isinstance(item, Event):
            event = dict(kind=item.kind, name=item.name, index=self.points - 1,
                         **{k: float(x) for k, x in item.point.values.items()})
            if item.kind in ENDS:
                self.end = item.message or item.kind
                event.update(message=item.message, extrapolated={k: float(x) for k, x in item.values.items()})
            self.events.append(event)
            return None
        values = {k: float(x) for k, x in item.values.items()}
        if self.growth:
            values.update(self.growth(item.X))
        with deferred_interrupt():
            self.points += 1
            previous, self.last = self.last, item
            try:
                if self.on_point:
                    self.on_point(values, item)
            except BaseException:            # not delivered (a cut row): not counted
                self.points -= 1
                self.last = previous
                raise
        return values

    def of_kind(self, *kinds: str) -> list[dict]:
        return [e for e in self.events if e["kind"] in kinds]

    def folds(self, keys: Sequence[str]) -> list[dict]:
        """The folds: ``keys`` of each."""
        return [{k: e[k] for k in keys} for e in self.of_kind("fold")]

    def extrema(self, keys: Sequence[str], name: str = "mdot") -> list[dict]:
        """The located extrema of ``name``: kind ("max"/"min") and ``keys``."""
        return [{"kind": e["kind"], **{k: e[k] for k in keys}}
                for e in self.of_kind("max", "min") if e["name"] == name]


def branch_growth(chute, parameter: str = "depth", hold: str | None = None,
                  relax: float | None = None) -> Callable[[np.ndarray], dict]:
    """X -> growth_rate (rightmost Re sigma, unit sqrt(g cos theta/d)) and stable (1/0, or
    "marginal" where the growth rate is within the eigen solve's accuracy of zero:
    :func:`~granflow_fem.solvers.stability.verdict`) of a point of ``chute``'s branch in
    ``parameter``: the closed chute (H fixed), or with ``relax`` the fed chute of MODEL.md 5c
    with that relaxation length."""
    flow = Transient(chute.model, fed=relax is not None)
    if relax is not None:
        flow.set_feed(0.0, relax)
    system, _ = chute.system(CONTINUATION[parameter].scalar, hold or "depth")

    def growth(X: np.ndarray) -> dict:
        sigma = growth_rate(flow, system.set, X)
        stable = verdict(sigma, flow.growth_accuracy)
        return {"growth_rate": sigma, "stable": stable if stable == "marginal" else int(stable)}

    return growth


# --- a branch as a run: checkpoints, resume, a tolerance -------------------------------------
CHECKPOINT_INTERVAL = 2.0    # s between checkpoints of a branch run (and one at every stop)
BRANCH_STATE_KEYS = ("X", "tangent", "s", "newton_its", "step", "meta")   # of a checkpoint
# the failures that end a branch run early (as an interrupt does), its points kept and its last
# one checkpointed: a failed solve, a failure of PETSc or SLEPc (the growth rates' eigenvalues)
STOPS = (ConvergenceError, NoSteadyState, PETSc.Error, SystemError)


def next_cells(history: list[tuple[int, float]], tol: float, degree: int) -> int:
    """The cells of the next pass of a branch run to ``tol`` after the passes ``history``
    ((cells, error estimate) of each): the estimate taken to fall as N^-p, p observed between
    the last two passes (at first degree + 1, the order of the FE error in mdot*), aiming at
    tol / 1.2^p; at most 4x the cells at a time (2x after a failed check)."""
    cells, estimate = history[-1]
    if not math.isfinite(estimate):
        return 2 * cells
    p = degree + 1.0
    if len(history) >= 2 and history[-2][1] > history[-1][1] > 0:
        (n0, e0), (n1, e1) = history[-2:]
        p = min(max(math.log(e0 / e1) / math.log(n1 / n0), 1.0), 2.0 * (degree + 1))
    return math.ceil(cells * min(1.2 * (estimate / tol) ** (1.0 / p), 4.0))


@dataclass
class BranchRun:
    """What :func:`run_branch` traced: its last pass and how the run ended.

    Attributes:
        record: the points and events of the last pass (its ``last`` point, ``end``, ...).
        meta: the checkpoint meta of the last pass (its arguments, cells, ...).
        checkpoint: the path of the run's checkpoint (None: none kept).
        completed: the branch was traced to its end and, with a tolerance, met it.
        reason: why it was not ("interrupted", the failure, the tolerance or point limit).
        error: the exception that stopped it (an interrupt or one of STOPS), if one did.
        interrupted: that exception was an interrupt.
        failed: it stopped by a failure: one of STOPS, or the tolerance not met.
        estimate: the error estimate of the last pass (with a tolerance; None: unchecked).
    """

    record: BranchRecorder
    meta: dict
    checkpoint: str | None
    completed: bool = True
    reason: str | None = None
    error: BaseException | None = None
    interrupted: bool = False
    failed: bool = False
    estimate: float | None = None

    @property
    def cells(self) -> int:
        return self.meta["cells"]

    def save(self, summary: dict | None = None) -> None:
        """Checkpoint the last point; while the run goes on with the events before it (those
        after it are found again), at its end with every event and its ``summary`` (a resume
        then only reports it)."""
        r = self.record
        if self.checkpoint is None or r.last is None:
            return
        events = r.events if summary is not None else \
            [e for e in r.events if e["index"] < r.points - 1]
        with deferred_interrupt():           # an interrupt waits for the file to be whole
            save_checkpoint(self.checkpoint, r.last, dict(self.meta, points=r.points,
                                                          events=events, summary=summary))


def run_branch(params: Parameters, lower: float, upper: float, *, parameter: str = "depth",
               hold: str | None = None, at: float | None = None, cells: int = 200,
               degree: int = 2, tol: float | None = None, stability: bool = False,
               relax: float | None = None, max_points: int | None = None,
               checkpoint: str | None = None, resume: tuple[Point, dict] | None = None,
               args: dict | None = None, closures: ClosureSet = LUN_JOHNSON_JACKSON,
               on_pass: Callable[[int, int | None], None] | None = None,
               on_point: Callable[[dict, BranchRecorder, int], None] | None = None,
               on_check: Callable[[int], None] | None = None,
               signalled: Callable[[], bool] | None = None) -> BranchRun:
    """The steady branch of :meth:`SteadyStates.branch` traced as a run that can stop and go on.

    Args:
        params: the parameter set.
        lower, upper, parameter, hold, at: the branch, as :meth:`SteadyStates.branch` takes them.
        cells, degree: the mesh; with ``tol`` the cells are chosen, from TOL_CELLS[0].
        tol: relative accuracy of what the branch reports (mdot* at its first and last points,
            the parameter and mdot* at its folds, its mdot* extrema): each pass is checked
            against twice its cells (:func:`branch_change`; twice the change bounds the error
            when it falls at least as 1/N) and the branch traced again on :func:`next_cells`
            cells (:func:`refine`) until the estimate meets tol.
        stability, relax: each point's growth_rate and stable (:func:`branch_growth`).
        max_points: stop after this many points (checkpointed: a resume continues).
        checkpoint: the .npz of the last point and the run's state, written every
            CHECKPOINT_INTERVAL s, at every stop and at the end (:meth:`BranchRun.save`); a
            new run removes an old one.
        resume: (point, meta) of a checkpoint of this run (``load_checkpoint``): the march
            goes on after its point, on its mesh, as the run would have.
        args: what defines the run, kept in each checkpoint's meta (a resume compares them).
        closures: the closure set of the chutes.
        on_pass(cells, keep): a pass begins on that mesh; keep: the points of the resumed run
            that it continues (None: a new branch, from its first point).
        on_point(values, record, cells): a point, its values with newton_iterations.
        on_check(cells): the mesh check of a pass begins.
        signalled(): whether an interrupt (SIGINT, SIGTERM) has arrived: it ends the run at the
            next point or check also where a solver took it for a failed solve.

    A failure of STOPS or an interrupt ends the run with its points kept (``BranchRun.error``),
    any other exception propagates.  Invalid arguments raise ValueError before anything is
    computed.
    """
    kw = dict(parameter=parameter, hold=hold, at=at)

    def interrupted() -> None:
        if signalled is not None and signalled():
            raise KeyboardInterrupt

    first = resume[1] if resume is not None else {
        "args": args, "points": 0, "events": [], "summary": None,
        "cells": TOL_CELLS[0] if tol is not None else cells, "history": []}
    # (cells, estimate) of the finished passes: a resumed run chooses its next meshes from
    # the passes before the checkpoint too, as the uninterrupted run does
    passes = [tuple(h) for h in first["history"]]

    def one_pass(n: int, previous: BranchRun | None) -> tuple[BranchRun, float | None]:
        """The branch on n cells (the first pass goes on from ``resume``) and its estimate."""
        if previous is None:
            meta, start = first, resume[0] if resume is not None else None
        else:
            meta, start = dict(first, points=0, events=[], summary=None, cells=n,
                               history=[list(h) for h in passes]), None
        disc = Discretization(cells=n, degree=degree)
        chute = SteadyStates(params, disc, closures=closures)
        meta = dict(meta, metadata=run_metadata(chute.model))   # what a resume must repeat
        marks = BranchMarks()
        items = marks.watch(chute.branch(lower, upper, resume=start, **kw))
        growth = branch_growth(chute, parameter, hold, relax) if stability else None
        record = BranchRecorder(growth, meta["events"], meta["points"], on_point and (
            lambda v, item: on_point(dict(v, newton_iterations=item.newton_its), record, n)))
        run = BranchRun(record, meta, checkpoint)
        if on_pass:
            on_pass(n, meta["points"] if start is not None else None)
        if start is None and checkpoint is not None:   # the checkpoint of a branch replaced
            Path(checkpoint).unlink(missing_ok=True)
        saved = time.monotonic()
        try:
            for item in items:
                if record.add(item) is None:
                    continue
                interrupted()
                if time.monotonic() - saved >= CHECKPOINT_INTERVAL:
                    run.save()
                    saved = time.monotonic()
                if max_points is not None and record.points >= max_points:
                    run.completed = False
                    run.reason = (f"stopped after {record.points} points (--max-points); "
                                  "--resume continues")
                    run.save()
                    break
            if run.completed and tol is not None:
                if start is not None:      # the events before the checkpoint, found again
                    marks = BranchMarks()
                    again = SteadyStates(params, disc, closures=closures)
                    for _ in marks.watch(again.branch(lower, upper, **kw)):
                        pass
                if on_check:
                    on_check(n)
                finer = SteadyStates(params, Discretization(cells=2 * n, degree=degree),
                              closures=closures)
                estimate = 2.0 * branch_change(finer, chute, parameter, hold, marks)
                interrupted()
                run.estimate = estimate
        except BaseException as err:
            stop = isinstance(err, KeyboardInterrupt) or bool(signalled and signalled())
            if not (stop or isinstance(err, STOPS)):
                raise
            run.completed, run.error, run.interrupted, run.failed = False, err, stop, not stop
            run.reason = ("interrupted" if stop else str(err)
                          if isinstance(err, (ConvergenceError, NoSteadyState))
                          else f"the PETSc/SLEPc solve failed: {err}")
            run.save()                     # where a resume continues (the CSV is cut there)
        return run, run.estimate if run.completed else None

    if tol is None:
        return one_pass(first["cells"], None)[0]
    done = refine(one_pass, tol, first["cells"], lambda history: next_cells(history, tol, degree),
                  passes)
    run = done.result
    if done.more is not None:
        run.completed, run.failed = False, True
        run.reason = (f"tol = {tol:g} not met: error estimate {done.estimate:.3g} on "
                      f"{done.cells} cells, and {done.more} cells would exceed {TOL_CELLS[1]}")
    return run



# --- data -------------------------------------------------------------------------------------
@dataclass
class Mark:
    """A numbered point of a branch (the paper's circles): its values and profiles."""

    number: int
    values: dict
    profiles: dict
    spec: object = None


@dataclass
class Branch:
    """A traced branch.

    Attributes:
        values: name -> array over the points in branch order (the evaluate() values).
        newton_iterations: per point.
        events: located folds and extrema: dicts with kind ("fold", "max", "min", ...), name,
            index (the point after which it lies), and the evaluate() values there.
        marks: the numbered points, in branch order, numbered from 1.
        end: why the trace ended: "left the range", the message of an end event, or the
            solver's message (the collisional branch ends on its dense-limit asymptote).
        wall_time: seconds.
    """

    values: dict[str, np.ndarray]
    newton_iterations: np.ndarray
    events: list[dict] = field(default_factory=list)
    marks: list[Mark] = field(default_factory=list)
    end: str = ""
    wall_time: float = 0.0

    def __len__(self) -> int:
        return len(self.newton_iterations)

    @property
    def depth(self) -> np.ndarray:
        return self.values["depth"]

    @property
    def mdot(self) -> np.ndarray:
        return self.values["mdot"]

    def events_of(self, kind: str) -> list[dict]:
        return [e for e in self.events if e["kind"] == kind]

    @property
    def stable(self) -> np.ndarray | None:
        """Per point: stable with H fixed (traced with ``stability=True``: growth rate below
        zero by more than the eigen solve resolves), else None."""
        g = self.values.get("growth_rate")
        return None if g is None else (g < 0) & ~self.marginal

    @property
    def marginal(self) -> np.ndarray | None:
        """Per point: the sign of the growth rate not resolved (neither stable nor unstable:
        :func:`~granflow_fem.solvers.stability.verdict`), None without ``stability=True``."""
        g, m = self.values.get("growth_rate"), self.values.get("marginal")
        if g is None:
            return None
        return np.zeros(len(g), bool) if m is None else np.asarray(m, bool)

    @property
    def verdicts(self) -> list[int | str] | None:
        """The ``stable`` column of a branch CSV: 1, 0 or "marginal" per point."""
        if self.stable is None:
            return None
        return ["marginal" if m else int(s) for s, m in zip(self.stable, self.marginal)]

    def report_stability(self) -> list[dict]:
        """Print where the stability (H fixed) changes along the branch, check that it changes
        exactly where the hold-up turns (a closed chute can lose stability only at a fold in
        H), and return the changes."""
        changes = self.stability_changes()
        marginal = np.count_nonzero(self.marginal)
        if marginal:
            print(f"  stability (closed chute): {marginal} of {len(self)} points marginal (the "
                  "growth rate's sign not resolved)")
        if changes:
            print(f"  stability (closed chute): "
                  f"{np.count_nonzero(~self.stable & ~self.marginal)} of {len(self)} "
                  "points unstable; changes between h/d = " + ", ".join(
                      f"{c['depth'][0]:.4f} and {c['depth'][1]:.4f} (H {c['holdup'][0]:.4f}, "
                      f"{c['holdup'][1]:.4f})" for c in changes))
        else:
            print(f"  stability (closed chute): all {len(self)} points stable (rightmost growth "
                  f"rate {self.values['growth_rate'].max():.3g})")
        turns = np.flatnonzero(np.diff(np.sign(np.diff(self.values["holdup"]))))
        assert len(changes) == len(turns), (changes, turns)
        return changes

    def stability_changes(self) -> list[dict]:
        """Where the stability changes between consecutive resolved points (stable and
        unstable, marginal points between them skipped): both points' values."""
        if self.stable is None:
            return []
        resolved = np.flatnonzero(~self.marginal)
        turns = np.flatnonzero(np.diff(self.stable[resolved].astype(int)))
        return [{k: (v[i], v[j]) for k, v in self.values.items()}
                for i, j in zip(resolved[turns], resolved[turns + 1])]

    @property
    def end_depth(self) -> float:
        """h/d where the branch ends: the chute's extrapolation to mdot* = 0 on an asymptote,
        else the last point's depth."""
        for e in self.events:
            if e["kind"] == "asymptote" and "depth" in e.get("extrapolated", {}):
                return float(e["extrapolated"]["depth"])
        return float(self.depth[-1])


def trace_branch(chute, lower: float, upper: float, marks: Sequence = (),
                 max_points: int | None = None, ds_max: float | None = None,
                 stability: bool = False) -> Branch:
    """Trace the depth branch of ``chute`` from h/d = lower up until it leaves [lower, upper].

    Args:
        chute: a :class:`granflow_fem.chute.SteadyStates`.
        lower, upper: the depth range.
        marks: the numbered points, each one of
            ``depth`` (float): the state where the branch first crosses that h/d (solved there);
            ``(depth, segment)``: the crossing after ``segment`` folds (0 = before the first fold;
            on an S-shaped branch 1 is the middle arc);
            ``"max"``, ``"min"``, ``"fold"``: the first located event of that kind;
            ``"end"``: the last point of the branch.
            They are numbered 1, 2, ... in branch order.
        max_points: passed to SteadyStates.branch.
        ds_max: largest arclength step (default: the chute's); smaller gives a smoother curve.
        stability: also compute each point's growth rate (rightmost eigenvalue, closed chute
            with H fixed: :meth:`granflow_fem.dynamics.Transient.growth_rates`), stored as the
            value "growth_rate", and "marginal" where its sign is not resolved;
            :meth:`Branch.stable` is then growth_rate < 0 where resolved.

    The trace ends when the branch leaves the range, at an "asymptote"/"end" event of the
    chute (the collisional branch's dense limit, nu -> nu0, T* -> 0), or at a ConvergenceError
    of the continuation: ``Branch.end`` says which, and the points found are kept either way.
    """
    sys_, cont = chute.system("depth")
    if ds_max is not None:
        cont.control = replace(cont.control, ds_max=ds_max)
    model = chute.model
    rows: list[dict] = []
    its: list[int] = []
    found: list[tuple[float, Mark]] = []      # (branch position, mark)
    pending = list(marks)
    t0 = time.perf_counter()

    def take(spec, values: dict, X: np.ndarray, position: float) -> None:
        sys_.set(X)
        prof = {k: np.array(v, copy=True) for k, v in model.profiles().items()}
        found.append((position, Mark(0, dict(values), prof, spec)))
        pending.remove(spec)

    growth = None
    if stability:
        def growth(X: np.ndarray, closed=branch_growth(chute)) -> dict:
            g = closed(X)
            return {"growth_rate": g["growth_rate"], "marginal": g["stable"] == "marginal"}
    record = BranchRecorder(growth)
    kw = {} if max_points is None else {"max_points": max_points}
    try:
        for item in chute.branch(lower, upper, **kw):
            last = record.last                 # the point before this item
            v = record.add(item)
            if v is None:
                event = record.events[-1]
                if event["kind"] in pending:
                    take(event["kind"], {k: event[k] for k in item.point.values},
                         item.point.X, len(rows) - (1.0 if event["kind"] in ENDS else 0.5))
                continue
            if last is not None:
                d0, d1 = last.values["depth"], v["depth"]
                for spec in list(pending):
                    if isinstance(spec, str):
                        continue
                    depth, segment = (spec, None) if np.isscalar(spec) else spec
                    if segment is not None and segment != len(record.of_kind("fold")):
                        continue
                    if (d0 - depth) * (d1 - depth) <= 0 and d0 != d1:
                        p = cont.solve_at(last.X, float(depth))
                        take(spec, {k: float(x) for k, x in p.values.items()}, p.X,
                             len(rows) - 1 + (depth - d0) / (d1 - d0))
            rows.append(v)
            its.append(item.newton_its)
        end = record.end or "left the range"
    except ConvergenceError as err:
        end = str(err)
    last = record.last
    if "end" in pending and last is not None:
        take("end", last.values, last.X, len(rows) - 1)
    if last is not None:                       # leave the chute at the branch's last state
        sys_.set(last.X)
    found.sort(key=lambda pm: pm[0])
    numbered = []
    for number, (_, mark) in enumerate(found, start=1):
        mark.number = number
        numbered.append(mark)
    values = {k: np.array([r[k] for r in rows]) for k in rows[0]} if rows else {}
    return Branch(values, np.array(its, dtype=int), record.events, numbered, end,
                  time.perf_counter() - t0)



ENDS = ("asymptote", "end")        # events by which a branch ends inside its range


