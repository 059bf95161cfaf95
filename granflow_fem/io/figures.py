"""Shared pieces of the figure demos: a traced branch with numbered points, and its plots.

Data side
    :func:`trace_branch` runs :meth:`granflow_fem.chute.steady.SteadyStates.branch` and keeps, per
    point, the values of :meth:`~granflow_fem.model.ChuteModel.evaluate` (depth h/d, hold-up H, mdot*, T0*,
    u_sl*, u_L*, mean and surface nu), the located folds and extrema, and the profiles
    (:meth:`~granflow_fem.model.ChuteModel.profiles`) at the numbered points the paper marks by
    circles on its mdot*-h/d curves (figures 6, 7, 10, 11).  :func:`write_branch_csv`,
    :func:`read_branch_csv` and :func:`write_marks` put them on disk (CSV, and XDMF through
    :class:`granflow_fem.io.ProfileSeries` with Time = point number).

Plot side (matplotlib, object interface only: no pyplot state, works under any backend)
    :func:`plot_branch` - mdot* against h/d, with the numbered points; with a boolean ``stable``
    array the unstable parts are drawn dashed, and the ``marginal`` points (the sign of their
    growth rate not resolved: :func:`~granflow_fem.solvers.stability.verdict`) dotted, each
    with an open diamond;
    :func:`plot_profiles` - one profile (nu, u*, T*, stresses) against y/h per numbered point;
    :func:`branch_figure` - the paper's four panels (a) mdot*-h/d, (b) nu, (c) u*, (d) T*.

Quantities are the paper's starred ones: mdot* = mdot/(rho_p (g d^3)^(1/2)),
u* = u/(g h sin theta)^(1/2), T* = T/(g d cos theta), stresses /(rho_p g d cos theta).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..chute.branch import Branch, Mark
from ..core.parameters import BRANCH_COLUMNS
from .tables import write_csv
from .xdmf import ProfileSeries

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


def write_branch_csv(path: Path | str, branch: Branch, extra: dict | None = None) -> None:
    """The branch points as CSV (BRANCH_COLUMNS, newton_iterations, and ``extra`` columns)."""
    extra = extra or {}
    columns = (*BRANCH_COLUMNS, "newton_iterations", *extra)
    rows = [{**{k: branch.values[k][i] for k in BRANCH_COLUMNS},
             "newton_iterations": int(branch.newton_iterations[i]),
             **{k: col[i] for k, col in extra.items()}} for i in range(len(branch))]
    write_csv(path, columns, rows)


def read_branch_csv(path: Path | str) -> dict[str, np.ndarray]:
    """Columns of a branch CSV (ours or ``granflow branch --out``).  A ``stable`` column, when
    present, holds verdicts (1/0, true/false, or "marginal": the sign of the growth rate not
    resolved) and comes back as two boolean arrays: ``stable`` (stable) and ``marginal``; a
    point in neither is unstable."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict[str, np.ndarray] = {}
    for name in (rows[0].keys() if rows else ()):
        col = [r[name].strip().lower() for r in rows]
        if name == "stable":
            known = {"1", "true", "yes", "0", "false", "no", "marginal"}
            if not known.issuperset(col):
                raise ValueError(f"{path}: stable column holds {sorted(set(col) - known)}, not "
                                 "1, 0 or marginal")
            out[name] = np.array([c in ("1", "true", "yes") for c in col])
            out["marginal"] = np.array([c == "marginal" for c in col])
        else:
            out[name] = np.array([float(c) for c in col])
    return out


def write_marks(path: Path | str, branch: Branch) -> tuple[Path, Path]:
    """The numbered points: a CSV of their values (``path`` .csv) and their profiles as an XDMF
    series with Time = point number (``path`` .xdmf + .h5).  Returns (csv, xdmf)."""
    path = Path(path)
    csv_path, xdmf_path = path.with_suffix(".csv"), path.with_suffix(".xdmf")
    write_csv(csv_path, ("point", *BRANCH_COLUMNS),
              [{"point": m.number, **m.values} for m in branch.marks])
    with ProfileSeries(xdmf_path) as series:
        for m in branch.marks:
            series.write(m.number, {**m.profiles, **{k: m.values[k] for k in BRANCH_COLUMNS}})
    return csv_path, xdmf_path


# --- plots ------------------------------------------------------------------------------------
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index runs of equal values in a boolean or integer array."""
    edges = np.flatnonzero(np.diff(mask.astype(int))) + 1
    bounds = [0, *edges.tolist(), len(mask)]
    return list(zip(bounds[:-1], bounds[1:]))


def plot_branch(ax: Axes, depth: np.ndarray, mdot: np.ndarray,
                stable: np.ndarray | None = None, marks: Sequence[Mark] = (),
                label: str | None = None, color: str | None = None, number_marks: bool = True,
                transpose: bool = False, unstable_label: str | None = None,
                marginal: np.ndarray | None = None, **style) -> None:
    """mdot* against h/d on ``ax`` (h/d against mdot* with ``transpose``).

    Args:
        depth, mdot: the branch in branch order.
        stable: optional boolean per point; unstable runs are drawn dashed (the legend gets
            one ``unstable_label`` entry, default "<label>, unstable (H fixed)").  None draws
            the whole branch solid.
        marginal: optional boolean per point (with ``stable``): points whose stability is not
            resolved (:func:`read_branch_csv`), neither stable nor unstable whatever
            ``stable`` says there, drawn dotted with open diamonds (one legend entry
            "<label>, marginal").
        marks: numbered points, drawn as open circles labelled with their numbers.
        label, color, style: passed to ``ax.plot``.
    """
    depth, mdot = np.asarray(depth, float), np.asarray(mdot, float)
    if unstable_label is None:
        unstable_label = f"{label}, unstable (H fixed)" if label else "unstable (H fixed)"

    def xy(d, m):
        return (m, d) if transpose else (d, m)

    if stable is None:
        (line,) = ax.plot(*xy(depth, mdot), label=label, color=color, **style)
        color = line.get_color()
    else:
        stable = np.asarray(stable, bool)
        unresolved = np.zeros_like(stable) if marginal is None else np.asarray(marginal, bool)
        for name, mask in (("stable", stable), ("marginal", unresolved)):
            if mask.shape != depth.shape:
                raise ValueError(f"{name} has shape {mask.shape}, the branch {depth.shape}")
        verdict = np.where(unresolved, 2, stable.astype(int))   # 0 unstable, 1 stable, 2 marginal
        labels = {1: label, 0: unstable_label, 2: f"{label}, marginal" if label else "marginal"}
        linestyles = {1: "-", 0: "--", 2: ":"}
        for a, b in _runs(verdict):
            kind = int(verdict[a])
            lab = labels.pop(kind, None)          # one legend entry per kind
            sl = slice(max(a - 1, 0), b)          # join each run to the one before
            (line,) = ax.plot(*xy(depth[sl], mdot[sl]), color=color, label=lab,
                              linestyle=linestyles[kind], **style)
            color = line.get_color()
        if unresolved.any():
            ax.plot(*xy(depth[unresolved], mdot[unresolved]), "D", mfc="white", mec=color,
                    ms=4, zorder=3)
    for m in marks:
        at = xy(m.values["depth"], m.values["mdot"])
        ax.plot(*at, "o", mfc="white", mec=color or "k", ms=5, zorder=3)
        if number_marks:
            ax.annotate(str(m.number), at, textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel(LABELS["mdot" if transpose else "depth"])
    ax.set_ylabel(LABELS["depth" if transpose else "mdot"])
    ax.autoscale(enable=True)           # fit every curve drawn so far, from the origin
    ax.relim()
    ax.autoscale_view()
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)


def _arcs(mdot: np.ndarray) -> tuple[int, int]:
    """Indices of the first local maximum of mdot* along the branch and of the next minimum."""
    falls = np.flatnonzero(np.diff(mdot) < 0)
    if not len(falls):
        raise ValueError("mdot* never falls along the branch: no S, no hysteresis")
    top = int(falls[0])
    rises = np.flatnonzero(np.diff(mdot[top:]) > 0)
    if not len(rises):
        raise ValueError("mdot* does not rise again after its maximum: no deep arc")
    return top, top + int(rises[0])


def _label_arc(ax: Axes, x: np.ndarray, y: np.ndarray, text: str, at: float, side: int,
               fontsize: float) -> None:
    """``text`` beside the curve (x, y), at the fraction ``at`` of its length on screen, offset
    along the normal to the left (side +1) or the right (-1) of the direction of travel."""
    screen = ax.transData.transform(np.column_stack([x, y]))
    length = np.r_[0.0, np.cumsum(np.hypot(*np.diff(screen, axis=0).T))]
    i = min(int(np.searchsorted(length, at * length[-1])), len(x) - 2)
    tangent = screen[i + 1] - screen[i]
    normal = side * np.array([-tangent[1], tangent[0]]) / np.hypot(*tangent)
    ax.annotate(text, (x[i], y[i]), textcoords="offset points", xytext=18 * normal,
                ha="left" if normal[0] > 0.3 else "right" if normal[0] < -0.3 else "center",
                va="bottom" if normal[1] > 0.3 else "top" if normal[1] < -0.3 else "center",
                fontsize=fontsize, style="italic")


def plot_feed_jumps(ax: Axes, depth: np.ndarray, mdot: np.ndarray,
                    peak: tuple[float, float], trough: tuple[float, float],
                    transpose: bool = False, colors: tuple[str, str] = ("0.3", "0.3"),
                    fontsize: float = 9) -> list:
    """The hysteresis of a fed chute on an S-shaped branch (section 4, figure 7a).

    With the feed fixed (mdot* controlled, docs/model.md §6) the branch is stable up to the
    local maximum of mdot* (the shallow arc), unstable between the maximum and the minimum
    (the middle arc) and stable beyond the minimum (the deep, locked arc).  A feed raised past
    the maximum makes the depth jump, at that mdot*, to the deep arc; lowered past the minimum,
    back to the shallow arc.  This names the three arcs and draws the two jumps as arrows at
    constant mdot*, with the corners of the loop numbered: 1 the maximum, 2 its landing on the
    deep arc, 3 the minimum, 4 its landing on the shallow arc.  Call it after the axes limits
    are set (the arc labels are placed on screen).

    Args:
        depth, mdot: the branch in branch order, shallow arc first, reaching the maximum's
            mdot* on the deep arc.
        peak, trough: (h/d, mdot*) of the located maximum and minimum of mdot*.
        transpose: h/d against mdot* (as :func:`plot_branch`).
        colors: of the upward and the downward jump.

    Returns:
        The two arrows (matplotlib Annotations), upward jump first.
    """
    depth, mdot = np.asarray(depth, float), np.asarray(mdot, float)
    top, bottom = _arcs(mdot)
    if mdot[-1] < peak[1]:
        raise ValueError(f"the deep arc ends at mdot* {mdot[-1]:.4g}, below the maximum "
                         f"{peak[1]:.4g}: the upward jump has nowhere to land")

    def xy(d, m):
        return (m, d) if transpose else (d, m)

    landing_up = (float(np.interp(peak[1], mdot[bottom:], depth[bottom:])), peak[1])
    landing_down = (float(np.interp(trough[1], mdot[:top + 1], depth[:top + 1])), trough[1])
    arrows = []
    for start, end, color in ((peak, landing_up, colors[0]), (trough, landing_down, colors[1])):
        arrows.append(ax.annotate("", xy=xy(*end), xytext=xy(*start), arrowprops=dict(
            arrowstyle="-|>", color=color, lw=1.6, mutation_scale=14, shrinkA=5, shrinkB=5)))
    # each number away from its arrow and arcs: offsets in points in the (mdot*, h/d) plane
    offsets = ((0, -12), (-8, 8), (-8, 6), (8, -8))
    for number, (d, m), (dm, dd) in zip(range(1, 5), (peak, landing_up, trough, landing_down),
                                        offsets):
        dx, dy = (dm, dd) if transpose else (dd, dm)
        ax.plot(*xy(d, m), "o", mfc="white", mec="k", ms=7, zorder=4)
        ax.annotate(str(number), xy(d, m), textcoords="offset points", xytext=(dx, dy),
                    ha="left" if dx > 0 else "right" if dx < 0 else "center",
                    va="bottom" if dy > 0 else "top" if dy < 0 else "center",
                    fontsize=fontsize, fontweight="bold")
    # the sides: the shallow and middle arcs labelled on the right of the direction of travel
    # in the (mdot*, h/d) plane, the deep arc on its left (mirrored in the (h/d, mdot*) plane)
    flip = 1 if transpose else -1
    for sl, text, at, side in ((slice(0, top + 1), "stable shallow arc", 0.55, -1),
                               (slice(top, bottom + 1), "unstable middle arc", 0.5, -1),
                               (slice(bottom, None), "stable deep (locked) arc", 0.35, 1)):
        _label_arc(ax, *xy(depth[sl], mdot[sl]), text, at, flip * side, fontsize)
    return arrows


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
            present when traced with ``stability=True``, with ``branch.marginal`` dotted).
        extra_curves: (depth, mdot, plot kwargs) added to panel (a).
        zoom: (h/d min, max, mdot* min, max) of an inset of panel (a), e.g. round the folds.
    """
    fig = Figure(figsize=(10, 8), layout="constrained")
    (a, b), (c, d) = fig.subplots(2, 2)
    marginal = branch.marginal if stable is None else None
    stable = branch.stable if stable is None else stable
    plot_branch(a, branch.depth, branch.mdot, stable=stable, marks=branch.marks, label="granflow",
                marginal=marginal)
    for dep, md, kw in extra_curves:
        a.plot(dep, md, **kw)
    a.legend(fontsize=8, loc="best" if zoom is None else "upper left")
    if zoom is not None:
        inset = a.inset_axes([0.6, 0.06, 0.38, 0.36])     # lower right: below the rising curve
        plot_branch(inset, branch.depth, branch.mdot, stable=stable, marks=branch.marks,
                    marginal=marginal)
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
