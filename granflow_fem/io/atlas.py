"""What an atlas writes: atlas.json and its tables (curves, cusps, ends), the cusp table of a
sweep, and the figures: the regime map of one atlas and the cusps of a sweep against the swept
parameter (matplotlib object interface, imported when a figure is drawn).  Every file is
written atomically."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..chute.regimes import KINDS
from ..core.files import atomic_open, atomic_paths

# the files of one atlas and of a sweep in its --out folder (a sweep adds the folder tasks/)
ATLAS_FILES = ("atlas.json", "curves.csv", "cusps.csv", "ends.csv", "regime_map.png")
SWEEP_FILES = ("sweep.json", "sweep_cusps.csv", "sweep_cusps.png", "tasks/")

# the reference points the regime map marks: the inclination of Fig 7, the depth of Table 3
FIG7_THETA, TABLE3_DEPTH = 15.0, 9.89


def write_json(path: Path, doc, indent: int | None = None) -> None:
    """``doc`` as JSON into ``path``."""
    with atomic_open(path) as f:
        f.write(json.dumps(doc, indent=indent))


def write_atlas(result: dict, out: Path) -> None:
    """atlas.json (the result of an atlas), curves.csv, cusps.csv, candidates.csv (the turns
    that are no verified cusp, with the reason) and ends.csv into ``out``."""
    write_json(out / "atlas.json", result, indent=1)
    over = result["parameter"]
    keys = (over, "depth", "mdot", "holdup")
    rows = [[i, c["kind"], *(p[k] for k in keys)] for i, c in enumerate(result["curves"])
            for p in c["points"]]
    write_rows(out / "curves.csv", ("curve", "kind") + keys, rows)
    write_rows(out / "cusps.csv", ("kind",) + keys, [[c["kind"], *(c[k] for k in keys)]
                                                     for c in result["cusps"]])
    write_rows(out / "candidates.csv", ("kind",) + keys + ("reason",),
               [[c["kind"], *(c[k] for k in keys), c["reason"]] for c in result["candidates"]])
    write_rows(out / "ends.csv", ("curve", "kind") + keys + ("reason",),
               [[e["curve"], e["kind"], *(e[k] for k in keys), e["reason"]]
                for e in result["ends"]])


def write_rows(path: Path, header, rows) -> None:
    """A CSV table: the header, then the rows (floats with 12 significant digits)."""
    with atomic_open(path) as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows([[f"{x:.12g}" if isinstance(x, float) else x for x in r] for r in rows])


# --- figures (matplotlib object interface) -------------------------------------------------------
def save_figure(fig, path: Path, dpi: int) -> None:
    """A matplotlib figure into ``path`` (format from its extension), atomically."""
    with atomic_paths([path]) as (staged,):
        fig.savefig(staged, dpi=dpi)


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
    hold-up extrema) and with the feed fixed (between mdot* extrema) hatched, the cusps (and
    as small hollow squares the other turns, the candidates), the 15 deg line of Fig 7 and
    the Table 3 point."""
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
        candidates = result["candidates"]
        if candidates:      # turns that are no verified cusp: small, grey, hollow
            ax.plot([c[over] for c in candidates], [c[key] for c in candidates], "s", mfc="none",
                    mec="0.5", ms=4, label="turn, no cusp (candidates)")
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
    fig.legend(handles=handles, fontsize=8, loc="outside lower center", ncol=3)   # off the data
    fig.suptitle(f"Regime atlas: {title}" if title else "Regime atlas")
    save_figure(fig, path, 130)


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
    handles, _ = axes[0].get_legend_handles_labels()
    if handles:                                          # no cusp found: nothing to name
        fig.legend(handles=handles, fontsize=8, loc="outside lower center", ncol=len(KINDS))
    fig.suptitle(f"Cusps against {field_name}")
    save_figure(fig, path, 120)
