"""Branches as a user asks for them: the items of :meth:`Chute.branch` sorted into points and
events with each point's stability, and traced branches with the paper's numbered points."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..core.errors import ConvergenceError
from ..core.parameters import CONTINUATION
from ..solvers.continuation import Event
from .transient import ChuteFlow, growth_rate



# --- branches ---------------------------------------------------------------------------------
class BranchRecorder:
    """The consumer of :meth:`granflow_fem.chute.Chute.branch` items.

    ``add(item)`` returns the values of a point (its evaluate() values, plus growth_rate and
    stable when a ``growth`` function is given) or None for an event, which is kept in
    ``events``: a dict with kind ("fold", "max", "min", "asymptote", "end"), name, index (the
    point after which it lies), message and extrapolated values (ends), and the values there.

    Args:
        growth: X -> {"growth_rate": ..., "stable": ...} of a point (see :func:`branch_growth`).
        events, points: the state of an earlier run that is continued (``--resume``).

    Attributes:
        points: points added; last: the latest point (a continuation Point); end: the message
        of an end event, None while the branch goes on.
    """

    def __init__(self, growth: Callable[[np.ndarray], dict] | None = None,
                 events: list[dict] | None = None, points: int = 0) -> None:
        self.growth, self.events, self.points = growth, list(events or []), points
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
        self.points += 1
        self.last = item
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
    """X -> growth_rate (rightmost Re sigma, unit sqrt(g cos theta/d)) and stable (1/0) of a
    point of ``chute``'s branch in ``parameter``: the closed chute (H fixed), or with ``relax``
    the fed chute of MODEL.md 5c with that relaxation length."""
    flow = ChuteFlow(chute.model, fed=relax is not None)
    if relax is not None:
        flow.set_feed(0.0, relax)
    system, _ = chute.system(CONTINUATION[parameter].scalar, hold or "depth")

    def growth(X: np.ndarray) -> dict:
        sigma = growth_rate(flow, system.set, X)
        return {"growth_rate": sigma, "stable": int(sigma < 0)}

    return growth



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
        """Per point: stable with H fixed (traced with ``stability=True``), else None."""
        g = self.values.get("growth_rate")
        return None if g is None else g < 0

    def report_stability(self) -> list[dict]:
        """Print where the stability (H fixed) changes along the branch, check that it changes
        exactly where the hold-up turns (a closed chute can lose stability only at a fold in
        H), and return the changes."""
        changes = self.stability_changes()
        if changes:
            print(f"  stability (closed chute): {np.count_nonzero(~self.stable)} of {len(self)} "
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
        """Where the stability changes between consecutive points: both points' values."""
        if self.stable is None:
            return []
        return [{k: (v[i], v[i + 1]) for k, v in self.values.items()}
                for i in np.flatnonzero(np.diff(self.stable.astype(int)))]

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
        chute: a :class:`granflow_fem.chute.Chute`.
        lower, upper: the depth range.
        marks: the numbered points, each one of
            ``depth`` (float): the state where the branch first crosses that h/d (solved there);
            ``(depth, segment)``: the crossing after ``segment`` folds (0 = before the first fold;
            on an S-shaped branch 1 is the middle arc);
            ``"max"``, ``"min"``, ``"fold"``: the first located event of that kind;
            ``"end"``: the last point of the branch.
            They are numbered 1, 2, ... in branch order.
        max_points: passed to Chute.branch.
        ds_max: largest arclength step (default: the chute's); smaller gives a smoother curve.
        stability: also compute each point's growth rate (rightmost eigenvalue, closed chute
            with H fixed: :meth:`granflow_fem.dynamics.ChuteFlow.growth_rates`), stored as the
            value "growth_rate"; :meth:`Branch.stable` is then growth_rate < 0.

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
            return {"growth_rate": closed(X)["growth_rate"]}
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


