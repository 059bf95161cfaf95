"""Shared pieces of the figure demos: a traced branch with numbered points, and its plots.

Data side
    :func:`trace_branch` runs :meth:`granflow_fem.chute.Chute.branch` and keeps, per point, the
    values of :meth:`~granflow_fem.model.ChuteModel.evaluate` (depth h/d, hold-up H, mdot*, T0*,
    u_sl*, u_L*, mean and surface nu), the located folds and extrema, and the profiles
    (:meth:`~granflow_fem.model.ChuteModel.profiles`) at the numbered points the paper marks by
    circles on its mdot*-h/d curves (figures 6, 7, 10, 11).  :func:`write_branch_csv`,
    :func:`read_branch_csv` and :func:`write_marks` put them on disk (CSV, and XDMF through
    :class:`granflow_fem.io.ProfileSeries` with Time = point number).

Plot side (matplotlib, object interface only: no pyplot state, works under any backend)
    :func:`plot_branch` - mdot* against h/d, with the numbered points; with a boolean ``stable``
    array the unstable parts are drawn dashed;
    :func:`plot_profiles` - one profile (nu, u*, T*, stresses) against y/h per numbered point;
    :func:`branch_figure` - the paper's four panels (a) mdot*-h/d, (b) nu, (c) u*, (d) T*.

Quantities are the paper's starred ones: mdot* = mdot/(rho_p (g d^3)^(1/2)),
u* = u/(g h sin theta)^(1/2), T* = T/(g d cos theta), stresses /(rho_p g d cos theta).
"""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .cli import BRANCH_COLUMNS
from .io import ProfileSeries

ENDS = ("asymptote", "end")       # events by which a branch ends inside its range

LABELS = {
    "depth": r"$h/d$",
    "mdot": r"$\dot m^* = \dot m/\rho_p (g d^3)^{1/2}$",
    "y_over_h": r"$y/h$",
    "nu": r"solids volume fraction $\nu$",
    "u_star": r"$u^* = u/(g h \sin\theta)^{1/2}$",
    "T": r"$T^* = T/(g d \cos\theta)$",
    "normal_stress": r"normal stress $/\rho_p g d \cos\theta$",
    "normal_stress_collisional": r"collisional + kinetic normal stress $/\rho_p g d \cos\theta$",
    "normal_stress_frictional": r"frictional normal stress $/\rho_p g d \cos\theta$",
}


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
    from .continuation import Event
    from .solver import ConvergenceError

    sys_, cont = chute.system("depth")
    if ds_max is not None:
        cont.control = replace(cont.control, ds_max=ds_max)
    model = chute.model
    rows: list[dict] = []
    its: list[int] = []
    events: list[dict] = []
    found: list[tuple[float, Mark]] = []      # (branch position, mark)
    pending = list(marks)
    folds = 0
    last = None                               # the latest point of the branch
    t0 = time.perf_counter()

    def take(spec, values: dict, X: np.ndarray, position: float) -> None:
        sys_.set(X)
        prof = {k: np.array(v, copy=True) for k, v in model.profiles().items()}
        found.append((position, Mark(0, dict(values), prof, spec)))
        pending.remove(spec)

    if stability:
        from .dynamics import ChuteFlow, growth_rate
        flow = ChuteFlow(model)
    kw = {} if max_points is None else {"max_points": max_points}
    end = "left the range"
    try:
        for item in chute.branch(lower, upper, **kw):
            if isinstance(item, Event):
                v = {k: float(x) for k, x in item.point.values.items()}
                event = dict(kind=item.kind, name=item.name, index=len(rows) - 1, **v)
                if item.kind in ENDS:           # the branch ends by itself
                    end = item.message or item.kind
                    event.update(message=item.message, extrapolated=dict(item.values))
                events.append(event)
                if item.kind == "fold":
                    folds += 1
                if item.kind in pending:
                    take(item.kind, v, item.point.X,
                         len(rows) - (1.0 if item.kind in ENDS else 0.5))
                continue
            v = {k: float(x) for k, x in item.values.items()}
            if last is not None:
                d0, d1 = last.values["depth"], v["depth"]
                for spec in list(pending):
                    if isinstance(spec, str):
                        continue
                    depth, segment = (spec, None) if np.isscalar(spec) else spec
                    if segment is not None and segment != folds:
                        continue
                    if (d0 - depth) * (d1 - depth) <= 0 and d0 != d1:
                        p = cont.solve_at(last.X, float(depth))
                        take(spec, {k: float(x) for k, x in p.values.items()}, p.X,
                             len(rows) - 1 + (depth - d0) / (d1 - d0))
            if stability:
                v["growth_rate"] = growth_rate(flow, sys_.set, item.X)
            rows.append(v)
            its.append(item.newton_its)
            last = item
    except ConvergenceError as err:
        end = str(err)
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
    return Branch(values, np.array(its, dtype=int), events, numbered, end,
                  time.perf_counter() - t0)


def write_branch_csv(path: Path | str, branch: Branch, extra: dict | None = None) -> None:
    """The branch points as CSV (BRANCH_COLUMNS, newton_iterations, and ``extra`` columns)."""
    extra = extra or {}
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*BRANCH_COLUMNS, "newton_iterations", *extra])
        for i in range(len(branch)):
            w.writerow([f"{branch.values[k][i]:.12g}" for k in BRANCH_COLUMNS]
                       + [int(branch.newton_iterations[i])]
                       + [_fmt(col[i]) for col in extra.values()])


def _fmt(x) -> str:
    if isinstance(x, (bool, np.bool_)):
        return str(int(x))
    return f"{float(x):.12g}"


def read_branch_csv(path: Path | str) -> dict[str, np.ndarray]:
    """Columns of a branch CSV (ours or ``granflow branch --out``); a ``stable`` column, when
    present, comes back as a boolean array (1/0, true/false)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict[str, np.ndarray] = {}
    for name in (rows[0].keys() if rows else ()):
        col = [r[name] for r in rows]
        if name == "stable":
            out[name] = np.array([c.strip().lower() in ("1", "true", "yes") for c in col])
        else:
            out[name] = np.array([float(c) for c in col])
    return out


def write_marks(path: Path | str, branch: Branch) -> tuple[Path, Path]:
    """The numbered points: a CSV of their values (``path`` .csv) and their profiles as an XDMF
    series with Time = point number (``path`` .xdmf + .h5).  Returns (csv, xdmf)."""
    path = Path(path)
    csv_path, xdmf_path = path.with_suffix(".csv"), path.with_suffix(".xdmf")
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["point", *BRANCH_COLUMNS])
        for m in branch.marks:
            w.writerow([m.number] + [f"{m.values[k]:.12g}" for k in BRANCH_COLUMNS])
    with ProfileSeries(xdmf_path) as series:
        for m in branch.marks:
            series.write(m.number, {**m.profiles, **{k: m.values[k] for k in BRANCH_COLUMNS}})
    return csv_path, xdmf_path


# --- plots ------------------------------------------------------------------------------------
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index runs of equal values in a boolean array."""
    edges = np.flatnonzero(np.diff(mask.astype(int))) + 1
    bounds = [0, *edges.tolist(), len(mask)]
    return list(zip(bounds[:-1], bounds[1:]))


def plot_branch(ax: Axes, depth: np.ndarray, mdot: np.ndarray,
                stable: np.ndarray | None = None, marks: Sequence[Mark] = (),
                label: str | None = None, color: str | None = None, number_marks: bool = True,
                **style) -> None:
    """mdot* against h/d on ``ax``.

    Args:
        depth, mdot: the branch in branch order.
        stable: optional boolean per point; unstable runs are drawn dashed (the legend gets
            one "unstable" entry).  None draws the whole branch solid.
        marks: numbered points, drawn as open circles labelled with their numbers.
        label, color, style: passed to ``ax.plot``.
    """
    depth, mdot = np.asarray(depth, float), np.asarray(mdot, float)
    if stable is None:
        (line,) = ax.plot(depth, mdot, label=label, color=color, **style)
        color = line.get_color()
    else:
        stable = np.asarray(stable, bool)
        if stable.shape != depth.shape:
            raise ValueError(f"stable has shape {stable.shape}, the branch {depth.shape}")
        labelled = {True: False, False: False}
        for a, b in _runs(stable):
            solid = bool(stable[a])
            lab = None
            if not labelled[solid]:
                lab = label if solid else (f"{label}, unstable (H fixed)" if label else "unstable (H fixed)")
                labelled[solid] = True
            sl = slice(max(a - 1, 0), b)          # join each run to the one before
            (line,) = ax.plot(depth[sl], mdot[sl], color=color, label=lab,
                              linestyle="-" if solid else "--", **style)
            color = line.get_color()
    for m in marks:
        ax.plot(m.values["depth"], m.values["mdot"], "o", mfc="white", mec=color or "k",
                ms=5, zorder=3)
        if number_marks:
            ax.annotate(str(m.number), (m.values["depth"], m.values["mdot"]),
                        textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel(LABELS["depth"])
    ax.set_ylabel(LABELS["mdot"])
    ax.autoscale(enable=True)           # fit every curve drawn so far, from the origin
    ax.relim()
    ax.autoscale_view()
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)


def plot_profiles(ax: Axes, marks: Sequence[Mark], quantity: str, label_each: bool = True,
                  legend: bool = False, label_y: float = 1.0, **style) -> None:
    """One profile of ``quantity`` (a key of ChuteModel.profiles()) against y/h per mark.

    y/h is the vertical axis (plane at the bottom, free surface at the top).  With
    ``label_each`` each curve carries its point number at y/h = ``label_y`` (1: above the free
    surface end; numbers that would overlap are stacked).
    """
    ends = []
    for m in marks:
        p = m.profiles
        (line,) = ax.plot(p[quantity], p["y_over_h"], label=f"{m.number}: h/d = "
                          f"{m.values['depth']:.3g}", **style)
        ends.append((float(np.interp(label_y, p["y_over_h"], p[quantity])), str(m.number),
                     line.get_color()))
    if label_each and ends:
        lo, hi = ax.get_xlim()
        last_x, level = -np.inf, 0
        for x, text, color in sorted(ends):
            level = level + 1 if x - last_x < 0.03 * (hi - lo) else 0
            last_x = x if level == 0 else last_x
            ax.annotate(text, (x, label_y), textcoords="offset points",
                        xytext=(3 if label_y < 1 else 0, 2 + 8 * level),
                        ha="left" if label_y < 1 else "center", fontsize=7, color=color)
    ax.set_xlabel(LABELS.get(quantity, quantity))
    ax.set_ylabel(LABELS["y_over_h"])
    ax.set_ylim(0.0, 1.12)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(fontsize=7, loc="best")


def branch_figure(branch: Branch, title: str, stable: np.ndarray | None = None,
                  extra_curves: Sequence[tuple[np.ndarray, np.ndarray, dict]] = (),
                  zoom: tuple[float, float, float, float] | None = None) -> Figure:
    """The paper's four panels: (a) mdot*-h/d with the numbered points, (b) nu, (c) u*, (d) T*
    profiles at them.

    Args:
        branch: the traced branch with its marks.
        title: the figure title.
        stable: boolean per branch point, unstable parts dashed (default: ``branch.stable``,
            present when traced with ``stability=True``).
        extra_curves: (depth, mdot, plot kwargs) added to panel (a).
        zoom: (h/d min, max, mdot* min, max) of an inset of panel (a), e.g. round the folds.
    """
    fig = Figure(figsize=(10, 8), layout="constrained")
    (a, b), (c, d) = fig.subplots(2, 2)
    stable = branch.stable if stable is None else stable
    plot_branch(a, branch.depth, branch.mdot, stable=stable, marks=branch.marks, label="granflow")
    for dep, md, kw in extra_curves:
        a.plot(dep, md, **kw)
    a.legend(fontsize=8, loc="best" if zoom is None else "upper left")
    if zoom is not None:
        inset = a.inset_axes([0.6, 0.06, 0.38, 0.36])     # lower right: below the rising curve
        plot_branch(inset, branch.depth, branch.mdot, stable=stable, marks=branch.marks)
        for dep, md, kw in extra_curves:
            inset.plot(dep, md, **{k: v for k, v in kw.items() if k != "label"})
        inset.set_xlim(zoom[0], zoom[1])
        inset.set_ylim(zoom[2], zoom[3])
        inset.set_xlabel("")
        inset.set_ylabel("")
        inset.tick_params(labelsize=7)
        a.indicate_inset_zoom(inset, edgecolor="0.5")
    plot_profiles(b, branch.marks, "nu", legend=True)
    plot_profiles(c, branch.marks, "u_star")
    plot_profiles(d, branch.marks, "T")
    for ax, tag in zip((a, b, c, d), "abcd"):
        ax.set_title(f"({tag})", loc="left", fontsize=10)
    fig.suptitle(title)
    return fig


def save(fig: Figure, path: Path | str) -> Path:
    """Write the figure as PNG (150 dpi) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    return path
