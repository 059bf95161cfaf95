"""The closure workbench: the closure sets of CFD codes and papers on the simplest flow there is.

What this asks
--------------
Anderson & Jackson (1992) concluded that proposed equations must be studied over a wide range
of conditions before they can be judged.  A CFD user picks kinetic-theory closures from a menu
(OpenFOAM's kineticTheory, MFIX) that cannot say what the choice does to steady chute flow.
Every closure set of :data:`SETS` (the paper's, OpenFOAM's fluidisedBed tutorial's as far as
the menu maps it, and the combinations CFD papers use most; docs/closures.md) is put through
the same questions, with the library's own solvers:

1. the mdot*(h/d) branch at theta = 15 deg on the smooth plane (frictional-collisional, Table
   1), from a thin layer at h/d = 1 to h/d = 40, with its folds in h/d, its mdot* extrema and
   the stability of every state with the hold-up H fixed (the rightmost eigenvalue of the
   closed chute, docs/model.md §6; what ``granflow branch --stability`` reports);
2. the range of theta in [12, 17.5] deg over which the set shows hysteresis (two folds in h/d
   inside the window h/d 1 to 40, Fig 7): from the fold curves of the regime atlas
   (``granflow atlas --kinds depth_fold``; the range's ends are the cusps where two folds are
   born, or where a fold leaves the window), on a coarse mesh;
3. which sets have no steady flow at all in the window, with the reason the solver gives.

Outputs (in $GRANFLOW_OUT/closure_workbench, default out/closure_workbench):
closure_workbench.png (every branch, folds marked, the parts unstable with H fixed dashed),
workbench.csv (the table, one row per set), branches.csv (every branch point of every set),
workbench.json (all of it, with the atlas's fold curves and each set's closures and constants).
With ``--docs`` also docs/closure_workbench.png and the table in docs/closures.md (between the
markers ``<!-- closures:workbench -->``).  ``--sets KEY,...`` runs some of the sets.  Progress
on stderr; a set whose solves fail is recorded with the failure and the others go on.  On CI
(environment variable CI set) the branch meshes are coarser, the atlas has two seeds.
The FE states of every set are checked against the collocation peer on the same closure
objects by benchmarks/closure_peer.py (``make bench``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from granflow_fem.chute.atlas import Atlas
from granflow_fem.chute.branch import STOPS, BranchRecorder, branch_growth
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.core.parameters import Parameters, make_parameters
from granflow_fem.discretize.model import Discretization
from granflow_fem.io.console import Progress
from granflow_fem.io.figures import LABELS, plot_branch, save
from granflow_fem.io.tables import write_block
from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON, ClosureSet
from granflow_fem.physics.menu import select

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(os.environ.get("GRANFLOW_OUT", "out")) / "closure_workbench"
CI = bool(os.environ.get("CI"))
THETA = 15.0                        # the inclination of the branches (Fig 7)
DEPTHS = (1.0, 40.0)                # the h/d window of the branches and of the atlas
ATLAS_THETA = (12.0, 17.5)          # the atlas's range of theta [deg]
CELLS = 60 if CI else 100           # P2 cells of the branches
ATLAS_CELLS, SEEDS = 40, (2 if CI else 4)    # the atlas's mesh and seed branches
BLOCK = "closures:workbench"        # the table's markers in docs/closures.md


@dataclass(frozen=True)
class WorkbenchSet:
    """One closure set of the workbench: a key, who uses it, its menu selection ("" is the
    paper's set) and what of its source the menu does not map."""

    key: str
    title: str
    selection: str
    note: str = ""

    def closures(self, params: Parameters) -> ClosureSet:
        return select(self.selection, params) if self.selection else LUN_JOHNSON_JACKSON


SETS = (
    WorkbenchSet("paper", "Anderson & Jackson (1992): Lun et al. (1984) with eta = 1, the wall "
                 "laws of Johnson & Jackson (1987)", ""),
    WorkbenchSet("openfoam-fluidisedBed", "OpenFOAM's multiphaseEuler/fluidisedBed tutorial",
                 "radial=SinclairJackson,pressure=Lun,viscosity=Gidaspow,"
                 "conductivity=Gidaspow,frictional=JohnsonJacksonSchaeffer,"
                 "wall=JohnsonJacksonParticleTheta",
                 "the tutorial's noSlip particle velocity is not on the menu (the paper's slip "
                 "law (17) kept); Table 1's e, nu0, Fr and the menu's alphaDeltaMin 0.05 for "
                 "its 0.8, 0.62, 0.05 Pa, 0.01"),
    WorkbenchSet("sinclair-jackson", "Sinclair & Jackson (1989) as the OpenFOAM.com releases' "
                 "twoPhaseEulerFoam fluidisedBed: the Johnson-Jackson walls of the paper",
                 "radial=SinclairJackson,pressure=Lun,viscosity=Gidaspow,"
                 "conductivity=Gidaspow,frictional=JohnsonJackson",
                 "JohnsonJackson's friction enters as Coulomb's"),
    WorkbenchSet("gidaspow", "Gidaspow (1994): CarnahanStarling, Lun and Gidaspow's transport "
                 "coefficients", "radial=CarnahanStarling,pressure=Lun,viscosity=Gidaspow,"
                 "conductivity=Gidaspow"),
    WorkbenchSet("syamlal-obrien", "MFIX's Syamlal, Rogers & O'Brien (1993) with "
                 "CarnahanStarling and Schaeffer's friction",
                 "radial=CarnahanStarling,pressure=SyamlalRogersOBrien,viscosity=Syamlal,"
                 "conductivity=Syamlal,frictional=Schaeffer"),
    WorkbenchSet("hrenya-sinclair", "Hrenya & Sinclair (1997): the mean-free-path-limited "
                 "Lun closures", "radial=SinclairJackson,pressure=Lun,viscosity=HrenyaSinclair,"
                 "conductivity=HrenyaSinclair,frictional=JohnsonJackson", "L/d = 10"),
    WorkbenchSet("lun-savage", "Lun et al. (1984) with e and the radial function of Lun & "
                 "Savage (1986)", "radial=LunSavage,pressure=Lun"),
    WorkbenchSet("ma-ahmadi", "the Ma & Ahmadi (1986) radial function (not in OpenFOAM)",
                 "radial=MaAhmadi"),
    WorkbenchSet("torquato", "the Torquato (1995) radial function (not in OpenFOAM)",
                 "radial=Torquato"),
    WorkbenchSet("schaeffer", "the paper's with Schaeffer's (1987) frictional pressure",
                 "frictional=Schaeffer"),
)
POINT_KEYS = ("depth", "mdot", "holdup", "T_base", "u_slip", "growth_rate", "stable")


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# --- 1. the branch at 15 deg ------------------------------------------------------------------
def trace(cs: ClosureSet, params: Parameters, progress: Progress) -> dict:
    """The depth branch over DEPTHS with each point's growth rate (H fixed): its points,
    folds, mdot* extrema, why it ended early (None: it left the window) and the points
    whose eigenvalues did not converge."""
    chute = SteadyStates(params, Discretization(cells=CELLS), closures=cs)
    closed = branch_growth(chute)
    unresolved: list[str] = []

    def growth(X: np.ndarray) -> dict:
        try:
            return closed(X)
        except ValueError as err:          # SLEPc found fewer eigenvalues than it was asked
            unresolved.append(str(err))
            return {"growth_rate": math.nan, "stable": -1}

    record = BranchRecorder(growth)
    points, end = [], None
    try:
        for item in chute.branch(*DEPTHS):
            values = record.add(item)
            if values is not None:
                points.append({k: values[k] for k in POINT_KEYS})
                progress.update(f"  branch: {len(points)} points, h/d {values['depth']:.3f}, "
                                f"mdot* {values['mdot']:.4g}")
        end = record.end
    except STOPS as err:                   # no first state, or the continuation stopped
        end = str(err)
    return {"points": points, "folds": record.folds(("depth", "mdot", "holdup")),
            "extrema": record.extrema(("depth", "mdot")), "end": end,
            "unresolved_stability": unresolved}


def unstable_runs(points: list[dict]) -> list[tuple[float, float]]:
    """The h/d ranges (first and last point) of the runs of points unstable with H fixed."""
    runs, start = [], None
    for i, p in enumerate(points + [{"stable": 1}]):
        if p["stable"] == 0 and start is None:
            start = i
        elif p["stable"] != 0 and start is not None:
            runs.append((points[start]["depth"], points[i - 1]["depth"]))
            start = None
    return runs


# --- 2. hysteresis over theta -----------------------------------------------------------------
def folds_at(curves: list[dict], theta: float) -> list[float]:
    """h/d of the folds at ``theta``: where the fold curves cross theta (linear between their
    points; a closed curve's last point joined to its first)."""
    depths = []
    for c in curves:
        th, d = np.array(c["points"] + c["points"][:1] * c["closed"]).T
        for i in np.flatnonzero((th[:-1] - theta) * (th[1:] - theta) < 0):
            depths.append(float(d[i] + (theta - th[i]) / (th[i + 1] - th[i]) * (d[i + 1] - d[i])))
    return sorted(depths)


def fold_curves(result: dict) -> list[dict]:
    """The atlas's fold curves: (theta, h/d) of each point, and whether the curve is closed."""
    closed = {e["curve"] for e in result["ends"] if e["reason"].startswith("closed curve")}
    return [{"points": [[p["theta"], p["depth"]] for p in c["points"]], "closed": i in closed}
            for i, c in enumerate(result["curves"]) if c["kind"] == "depth_fold"]


def hysteresis(result: dict, curves: list[dict]) -> list[dict]:
    """The ranges of theta with at least two folds in h/d (three states share a depth), from
    the atlas's fold curves: the count changes only where a curve turns in theta (a cusp) or
    ends; each range's ends with what bounds them."""
    lo, hi = result["range"]
    breaks = {lo, hi}
    for c in curves:
        th = [p[0] for p in c["points"]]
        breaks.update((th[0], th[-1]))
        breaks.update(th[i] for i in range(1, len(th) - 1)
                      if (th[i] - th[i - 1]) * (th[i + 1] - th[i]) <= 0)
    edges = sorted(b for b in breaks if lo <= b <= hi)
    ranges: list[list[float]] = []
    for a, b in zip(edges, edges[1:]):
        if b - a > 1e-9 and len(folds_at(curves, 0.5 * (a + b))) >= 2:
            if ranges and ranges[-1][1] == a:
                ranges[-1][1] = b
            else:
                ranges.append([a, b])
    return [{"from": a, "to": b, "bounds": [bound(result, curves, a), bound(result, curves, b)]}
            for a, b in ranges]


def bound(result: dict, curves: list[dict], theta: float) -> str:
    """What ends a hysteresis range at ``theta``: a cusp, a fold leaving the h/d window (or
    another end of its curve), the turn of a closed curve next to its start (where the atlas
    locates no cusp), or the atlas's range."""
    for cusp in result["cusps"] + result["candidates"]:
        if abs(cusp["theta"] - theta) < 1e-3:
            return f"cusp at h/d {cusp['depth']:.3g}" + (" (unverified)" if "reason" in cusp
                                                           else "")
    for end in result["ends"]:
        reason = end["reason"]
        if abs(end["theta"] - theta) < 1e-9 and not reason.startswith("closed curve"):
            why = "" if "leaves the window" in reason else \
                " (its curve stops: a singular point)" if "singular point" in reason \
                else f" ({reason})"
            return f"fold at h/d {end['depth']:.3g}{why}"
    for c in curves:
        if c["closed"] and theta in (c["points"][0][0], c["points"][-1][0]):
            return f"a turn of a closed fold curve near h/d {c['points'][0][1]:.3g}"
    return "the atlas's range"


class WorkbenchAtlas(Atlas):
    """The atlas with one more seed branch, at THETA: every fold of the branches of question
    1 seeds a curve (on the atlas's coarser mesh)."""

    def seed_values(self) -> np.ndarray:
        return np.sort(np.append(super().seed_values(), THETA))


def atlas_folds(cs: ClosureSet, params: Parameters, progress: Progress) -> dict:
    """The fold curves over ATLAS_THETA (``granflow atlas --kinds depth_fold``, one more seed
    at THETA), their hysteresis ranges and the folds they give at THETA."""
    atlas = WorkbenchAtlas(params, Discretization(cells=ATLAS_CELLS), "theta", *ATLAS_THETA, DEPTHS,
                  SEEDS, ("depth_fold",), closures=cs)
    failure = None
    try:
        result = atlas.run(lambda m: progress.update(f"  atlas: {m}") if m else None)
    except (*STOPS, ValueError, ArithmeticError) as err:    # the curves so far are kept
        failure = f"{type(err).__name__}: {err}"
        result = atlas.result()
    curves = fold_curves(result)
    return {"ranges": hysteresis(result, curves), "folds_at_theta": folds_at(curves, THETA),
            "failure": failure,
            "cusps": [{k: c[k] for k in ("theta", "depth", "mdot")} for c in result["cusps"]],
            "ends": [{k: e[k] for k in ("theta", "depth", "reason")} for e in result["ends"]],
            "seed_failures": result["seed_failures"], "curves": curves}


# --- the sets --------------------------------------------------------------------------------
def run_set(ws: WorkbenchSet, params: Parameters) -> dict:
    """Both questions for one set; a solver failure is recorded under "failure"."""
    cs = ws.closures(params)
    out = {"key": ws.key, "title": ws.title, "selection": ws.selection or "(the paper's)",
           "paper": not ws.selection, "note": ws.note, "closures": cs.metadata()}
    progress = Progress()
    t0 = time.perf_counter()
    out["branch"] = trace(cs, params, progress)
    progress.done()
    b = out["branch"]
    log(f"  branch: {len(b['points'])} points, {len(b['folds'])} folds, "
        f"{len(b['extrema'])} extrema ({time.perf_counter() - t0:.1f} s)"
        + (f"; ended: {b['end']}" if b["end"] else ""))
    if b["points"]:
        t0 = time.perf_counter()
        out["atlas"] = atlas_folds(cs, params, progress)
        progress.done()
        a = out["atlas"]
        log(f"  atlas: {len(a['curves'])} fold curves, {len(a['cusps'])} cusps, hysteresis "
            f"{range_text(a)} ({time.perf_counter() - t0:.1f} s)")
    return out


def range_text(atlas: dict) -> str:
    """The hysteresis ranges with their bounds; where the atlas stopped, those of the curves
    it traced before, and why."""
    text = "; ".join(f"{r['from']:.2f}-{r['to']:.2f} ({r['bounds'][0]}; {r['bounds'][1]})"
                     for r in atlas["ranges"]) or "none"
    if atlas["failure"]:
        text += f" (from the curves traced before the atlas stopped: {atlas['failure']})"
    return text


def row(s: dict) -> dict:
    """The table's row of one set."""
    b = s["branch"]
    pts = b["points"]
    notes = [s["note"]] if s["note"] else []
    if not pts:
        return {"set": s["key"], "closures": s["selection"], "folds": "", "extrema": "",
                "hysteresis": "", "stable": "",
                "note": "; ".join(notes + [f"no steady flow: {b['end']}"])}
    if b["end"]:
        notes.append(f"branch ended at h/d {pts[-1]['depth']:.3g}: {b['end']}")
    folds = ", ".join(f"{f['depth']:.3f}" for f in b["folds"]) or "none"
    extrema = ", ".join(f"{e['kind']} {e['mdot']:.4g} (h/d {e['depth']:.3f})"
                        for e in b["extrema"]) or "none"
    unstable = unstable_runs(pts)
    rates = [p["growth_rate"] for p in pts if p["stable"] == 0]
    stable = "yes" if not unstable else "unstable h/d " + ", ".join(
        f"{a:.2f}-{c:.2f}" for a, c in unstable) + f" (growth rate up to {max(rates):.2g})"
    if b["unresolved_stability"]:
        stable += f" (eigenvalues unresolved at {len(b['unresolved_stability'])} points)"
    atlas = s["atlas"]
    if len(atlas["folds_at_theta"]) != len(b["folds"]):
        notes.append(f"the atlas's fold curves ({ATLAS_CELLS} cells) cross {THETA:g} deg at h/d "
                     + (", ".join(f"{d:.3g}" for d in atlas["folds_at_theta"]) or "nowhere")
                     + ", not all on this branch")
    notes.append(f"mdot* {pts[0]['mdot']:.3g} to {pts[-1]['mdot']:.3g} over h/d "
                 f"{pts[0]['depth']:.3g}-{pts[-1]['depth']:.3g}")
    return {"set": s["key"], "closures": s["selection"], "folds": folds, "extrema": extrema,
            "hysteresis": range_text(atlas), "stable": stable, "note": "; ".join(notes)}


TABLE_COLUMNS = (("set", "set"), ("closures", "closures"), ("folds", "folds h/d"),
                 ("extrema", "mdot* extrema"), ("hysteresis", "hysteresis theta [deg]"),
                 ("stable", "stable (H fixed)?"), ("note", "note"))


def table(rows: list[dict], seconds: float) -> str:
    """The Markdown table of docs/closures.md."""
    none = [r["set"] for r in rows if "no steady flow" in r["note"]]
    lines = [f"Smooth plane, frictional-collisional, Table 1's parameters; branches at "
             f"{THETA:g} deg from h/d {DEPTHS[0]:g} to {DEPTHS[1]:g} on {CELLS} P2 cells with "
             f"each state's stability (H fixed); hysteresis from the fold curves of the atlas "
             f"over theta {ATLAS_THETA[0]:g}-{ATLAS_THETA[1]:g} deg ({ATLAS_CELLS} cells, "
             f"{SEEDS} seeds and one at {THETA:g} deg). Sets with no steady flow in the window: "
             f"{', '.join(none) or 'none'}. `python demos/closure_workbench.py --docs`, "
             f"{seconds:.0f} s.", "",
             "| " + " | ".join(h for _, h in TABLE_COLUMNS) + " |",
             "|" + "---|" * len(TABLE_COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(r[k].replace("|", "/") for k, _ in TABLE_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


# --- the figure -------------------------------------------------------------------------------
def figure(sets: list[dict]) -> Figure:
    """mdot* against h/d of every set: (a) the window on a log scale, (b) the shallow layers."""
    fig = Figure(figsize=(13, 6), layout="constrained")
    axes = fig.subplots(1, 2)
    mdots, handles, labels = [], [], []
    colors = iter(f"C{i}" for i in range(20))
    for s in sets:
        pts = s["branch"]["points"]
        color, width = ("k", 2.2) if s["paper"] else (next(colors), 1.4)
        handles.append(Line2D([], [], color=color, lw=width))
        labels.append(s["key"] + ("" if pts else " (no steady flow)"))
        if not pts:
            continue
        d, m = (np.array([p[k] for p in pts]) for k in ("depth", "mdot"))
        stable = np.array([p["stable"] != 0 for p in pts])     # unresolved ones drawn solid
        mdots.append(m)
        for ax in axes:
            plot_branch(ax, d, m, stable, color=color, unstable_label="_nolegend_", lw=width)
            for f in s["branch"]["folds"]:
                ax.plot(f["depth"], f["mdot"], "o", mfc="white", mec=color, ms=6, zorder=3)
    a, b = axes
    if mdots:
        allm = np.concatenate(mdots)
        a.set_yscale("log")
        a.set_ylim(0.5 * allm[allm > 0].min(), 2.0 * allm.max())
    a.set_xlim(0.0, DEPTHS[1])
    b.set_xlim(0.0, 12.0)
    b.set_ylim(0.0, 16.0)
    a.set_title(f"(a) theta = {THETA:g} deg, smooth plane", loc="left", fontsize=10)
    b.set_title("(b) the shallow layers", loc="left", fontsize=10)
    handles += [Line2D([], [], color="k", ls="--"),
                Line2D([], [], color="k", ls="", marker="o", mfc="white")]
    labels += ["unstable (H fixed)", "fold in h/d"]
    fig.legend(handles, labels, loc="outside right center", fontsize=8)
    for ax in axes:
        ax.set_xlabel(LABELS["depth"])
        ax.set_ylabel(LABELS["mdot"])
    fig.suptitle("The closure workbench: the steady branch of each closure set")
    return fig


def write_rows(path: Path, columns: Sequence[str], rows: list[dict]) -> None:
    """A CSV of text and numbers (the sets' keys in it)."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, list(columns))
        writer.writeheader()
        writer.writerows(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--docs", action="store_true", help="also write docs/closure_workbench.png "
                    "and the table in docs/closures.md")
    ap.add_argument("--sets", help="comma-separated keys of the sets to run (default all: "
                    + ", ".join(s.key for s in SETS) + ")")
    args = ap.parse_args(argv)
    keys = args.sets.split(",") if args.sets else [s.key for s in SETS]
    unknown = sorted(set(keys) - {s.key for s in SETS})
    if unknown:
        ap.error(f"unknown sets {unknown}; sets: {', '.join(s.key for s in SETS)}")
    params = make_parameters("smooth", "frictional-collisional", theta=THETA)
    t0 = time.perf_counter()
    results = []
    for i, ws in enumerate(s for s in SETS if s.key in keys):
        log(f"[{i + 1}/{len(keys)}] {ws.key}: {ws.selection or 'the paper set'}")
        results.append(run_set(ws, params))
    seconds = time.perf_counter() - t0
    rows = [row(s) for s in results]
    OUT.mkdir(parents=True, exist_ok=True)
    png = save(figure(results), OUT / "closure_workbench.png")
    write_rows(OUT / "workbench.csv", [k for k, _ in TABLE_COLUMNS], rows)
    write_rows(OUT / "branches.csv", ("set",) + POINT_KEYS,
               [dict(p, set=s["key"]) for s in results for p in s["branch"]["points"]])
    (OUT / "workbench.json").write_text(json.dumps(
        {"theta": THETA, "depths": DEPTHS, "atlas_theta": ATLAS_THETA, "cells": CELLS,
         "atlas_cells": ATLAS_CELLS, "seeds": SEEDS, "wall_time_s": seconds, "sets": results,
         "table": rows}, indent=1, default=float) + "\n")
    if args.docs:
        shutil.copyfile(png, ROOT / "docs" / "closure_workbench.png")
        write_block(ROOT / "docs" / "closures.md", BLOCK, table(rows, seconds),
                    "## The closure workbench")
    for r in rows:
        log(f"{r['set']}: folds {r['folds'] or '-'}; extrema {r['extrema'] or '-'}; "
            f"hysteresis {r['hysteresis'] or '-'}; stable {r['stable'] or '-'}; {r['note']}")
    log(f"closure workbench: {len(results)} sets in {seconds:.0f} s; wrote {OUT}"
        + (", docs/closure_workbench.png, docs/closures.md" if args.docs else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
