"""``granflow atlas`` against AUTO-07p's two-parameter continuation (issue 23), in one run.

    python benchmarks/auto07p/compare.py [--ntst 100,200] [--report-only]

Runs ``two_parameter.fold_curves`` at each NTST, then ``granflow atlas --from 12 --to 17.5
--out DIR --json`` as a whole process (its CPU time from RUSAGE_CHILDREN, as AUTO's), and
compares the cusps (theta, h/d) and the curves' h/d at ``two_parameter.SECTIONS``: the atlas's
own sections at 15 deg, elsewhere its curve points interpolated (cubic in chord length).  The
reference is AUTO at its finest NTST; AUTO's coarser NTST against it is its own mesh error.
Writes ``two_parameter.json`` (AUTO's runs, the atlas's cusps and times, the comparison) and the
section "Atlas against AUTO-07p's two-parameter continuation" of ``benchmarks/REPORT.md``: the
block between ``<!-- numbers:auto2p -->`` markers (docs_numbers.py's form), appended where
REPORT.md has none (work_precision.py rewrites REPORT.md without it; ``make bench`` runs this
after it).  ``--report-only`` renders the section from the JSON alone; ``--atlas-only``
runs the atlas again against the AUTO runs stored there and prints the section.  The
breakdown of the atlas's time that ``atlas_profile.py`` wrote into the JSON (dated) is rendered
at the section's end.  Exit codes: 0 done, 1
AUTO or the atlas failed, 2 bad input, 3 AUTO-07p or gfortran not installed (one line; the
section is rendered from the JSON of the last run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from benchmarks.auto07p import atlas_profile  # noqa: E402
from benchmarks.auto07p import run as auto  # noqa: E402
from benchmarks.auto07p import two_parameter as tp  # noqa: E402
from benchmarks.docs_numbers import e, para  # noqa: E402
from granflow_fem.core.parameters import make_parameters  # noqa: E402

REPORT = HERE.parent / "REPORT.md"
NAME = "auto2p"
TITLE = "## Atlas against AUTO-07p's two-parameter continuation"
TARGETS = {"cusp": 1e-5, "section": 5e-4, "cpu": 0.25}     # issue 23's goals
KEYS = ("depth_fold", "mdot_extremum")
BRANCH_CELLS = 800        # the one-parameter branch that checks a section off by more than the
                          # goal (4 times the default mesh)
MATCH = 1e-3              # an atlas cusp farther from AUTO's (relative theta or h/d): none


def atlas_process(lower: float, upper: float, out: Path, extra: tuple[str, ...] = ()) -> dict:
    """``granflow atlas`` over [lower, upper] (and the options ``extra``) as a process: its
    atlas.json and its time."""
    sections = ",".join(f"{t:g}" for t in tp.SECTIONS if lower <= t <= upper)
    cmd = [sys.executable, "-m", "granflow_fem", "atlas", "--from", f"{lower:g}", "--to",
           f"{upper:g}", "--sections", sections, "--out", str(out), "--json", *extra]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise RuntimeError(f"granflow atlas exited with {res.returncode}: "
                           f"{res.stderr.strip()[-400:]}")
    result = json.loads((out / "atlas.json").read_text())
    return dict(command=" ".join(["granflow", *cmd[3:]]), result=result, wall_s=wall,
                cpu_s=(after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))


def branch_checks(sections: list[dict], cells: int = BRANCH_CELLS) -> None:
    """For every section off by more than the goal: the points of its kind on the
    one-parameter branch (``granflow branch`` at that theta, h/d from half to twice AUTO's, on
    ``cells`` cells) as an independent third value, nearest AUTO's h/d, under ``branch``."""
    for s in sections:
        if s["error"] is None or s["error"] <= TARGETS["section"]:
            continue
        with tempfile.TemporaryDirectory(prefix="granflow-branch-") as work:
            cmd = [sys.executable, "-m", "granflow_fem", "branch", "--theta", f"{s['theta']:g}",
                   "--from", f"{max(1.0, 0.5 * s['auto']):g}", "--to", f"{2 * s['auto']:g}",
                   "--cells", str(cells), "--out", str(Path(work) / "branch.csv"), "--json"]
            res = subprocess.run(cmd, capture_output=True, text=True,
                                 env=dict(os.environ, OMP_NUM_THREADS="1"))
        if res.returncode != 0:
            continue
        found = json.loads(res.stdout)["folds" if s["kind"] == "depth_fold" else "mdot_extrema"]
        depth = nearest([p["depth"] for p in found], s["auto"])
        s["branch"] = {"cells": cells, "depth": depth}


def crossings(points: list[dict], theta: float) -> list[float]:
    """h/d where a curve (points with theta, depth) crosses ``theta``: the cubic through the
    four points around each crossing, in chord length of (theta, ln h/d)."""
    th = np.array([p["theta"] for p in points])
    lnd = np.log([p["depth"] for p in points])
    t = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(th), np.diff(lnd)))])
    found = []
    for i in np.nonzero((th[:-1] - theta) * (th[1:] - theta) <= 0)[0]:
        j = slice(max(i - 1, 0), min(i + 3, len(th)))
        c_th = np.polyfit(t[j] - t[i], th[j], len(th[j]) - 1)
        c_d = np.polyfit(t[j] - t[i], lnd[j], len(th[j]) - 1)
        lo, hi = 0.0, t[i + 1] - t[i]
        up = th[i + 1] > th[i]
        for _ in range(60):                         # bisection on the monotone segment
            mid = 0.5 * (lo + hi)
            if (np.polyval(c_th, mid) < theta) == up:
                lo = mid
            else:
                hi = mid
        found.append(float(np.exp(np.polyval(c_d, 0.5 * (lo + hi)))))
    return found


def nearest(values: list[float], x: float) -> float | None:
    """The value nearest ``x``, None if none is within 1 % (no such curve there)."""
    v = min(values, key=lambda v: abs(v / x - 1), default=None)
    return v if v is not None and abs(v / x - 1) < 1e-2 else None


def rel(a: float | None, b: float) -> float | None:
    return None if a is None else abs(a / b - 1)


def _near(points: list[dict], c: dict) -> dict | None:
    """The point of ``points`` (theta, depth) nearest ``c`` within MATCH, or None."""
    close = [k for k in points if abs(k["theta"] / c["theta"] - 1) < MATCH
             and abs(k["depth"] / c["depth"] - 1) < 10 * MATCH]
    return min(close, key=lambda k: abs(k["theta"] / c["theta"] - 1)
               + abs(k["depth"] / c["depth"] - 1), default=None)


def auto_turns(run: dict, kind: str) -> list[dict]:
    """AUTO's points of a kind that stand for cusps: its limit points in theta, and the ends of
    curves where its Newton failed (MX) without one (marked ``mx``)."""
    return [dict(c, mx=False) for c in run["cusps"] if c["kind"] == kind] + [
        dict({k: x[k] for k in tp.COLUMNS}, mx=True) for c in run["curves"]
        if c["kind"] == kind for x in c["ends"] if x["reason"].startswith("MX")]


def comparison(runs: list[dict], atlas: dict) -> dict:
    """The atlas's cusps and the curves' sections against the finest AUTO run (its cusps, or
    where its curve stopped near one), and the coarser AUTO runs against the finest."""
    ref = runs[-1]
    cusps, matched = [], []
    for k in atlas["cusps"]:
        a = _near(auto_turns(ref, k["kind"]), k)
        matched.append(a)
        coarse = [a and _near(auto_turns(r, k["kind"]), a) for r in runs]
        cusps.append(dict(
            kind=k["kind"], atlas={x: k[x] for x in tp.COLUMNS}, verified=k.get("verified"),
            auto=a, theta_err=a and abs(k["theta"] / a["theta"] - 1),
            depth_err=a and abs(k["depth"] / a["depth"] - 1),
            auto_ntst={r["ntst"]: c and [abs(c["theta"] / a["theta"] - 1),
                                         abs(c["depth"] / a["depth"] - 1)]
                       for r, c in zip(runs, coarse)}))
    unmatched = [c for c in ref["cusps"]
                 if not any(m and not m["mx"] and m["theta"] == c["theta"] for m in matched)]
    sections = []
    for i, curve in enumerate(ref["curves"]):
        for theta, depth in curve["sections"]:
            values = [s["depth"] for s in atlas["sections"] if s["kind"] == curve["kind"]
                      and abs(s["theta"] - theta) < 1e-9]
            if not values:          # a run without the section: from the curve's points
                values = [d for c in atlas["curves"] if c["kind"] == curve["kind"]
                          for d in crossings(c["points"], theta)]
            theirs = nearest(values, depth)
            coarse = [nearest([d for t, d in r["curves"][i]["sections"] if t == theta], depth)
                      if i < len(r["curves"]) else None for r in runs]
            sections.append(dict(kind=curve["kind"], curve=i, theta=theta, auto=depth,
                                 atlas=theirs, error=rel(theirs, depth),
                                 auto_ntst={r["ntst"]: rel(d, depth)
                                            for r, d in zip(runs, coarse)}))
    timed = next((r for r in runs if r["ntst"] == 100), runs[0])
    return dict(reference_ntst=ref["ntst"], timed_ntst=timed["ntst"], cusps=cusps,
                auto_only=unmatched, sections=sections,
                cpu_ratio=atlas["cpu_s"] / timed["cpu_s"])


# --- the REPORT.md section ----------------------------------------------------------------
def _x(v: float | None, fmt: str = ".6f") -> str:
    return "-" if v is None else format(v, fmt)


def _e(v: float | None, none: str = "-") -> str:
    return none if v is None else e(v)


def _mesh(atlas: dict) -> str:
    """The atlas's meshes in words: the reported one and, if coarser, the one it traced on."""
    fine = f"{atlas['cells']} P{atlas['degree']} cells"
    trace = atlas.get("trace_mesh")
    if not trace or trace["cells"] == atlas["cells"]:
        return f"default mesh, {fine}"
    return (f"curves traced on {trace['cells']} P{trace['degree']} cells, cusps, sections "
            f"and curve ends solved again on the default {fine}")


def section(doc: dict) -> str:
    """The markdown between the markers: cusps, sections, times, verdict."""
    runs, atlas, cmp = doc["runs"], doc["atlas"], doc["comparison"]
    ref = cmp["reference_ntst"]
    coarse = [r["ntst"] for r in runs if r["ntst"] != ref]
    lines = [para(
        f"AUTO-07p (`benchmarks/auto07p/two_parameter.py`: granflow.f90 with exact state "
        f"Jacobians, JAC = -1, NCOL 4) follows the two folds in h/d and the two mdot* extrema "
        f"of the 15 deg branch over theta, both ways, to theta {doc['range'][0]:g} / "
        f"{doc['range'][1]:g}, the h/d window [1, 40], its first limit point in theta (a cusp)"
        f" or where its Newton fails (MX: exact locking puts corners into the curves).  Against "
        f"it, `{re.sub(r'--out \S+', '--out DIR', atlas['command'])}` ({_mesh(atlas)}, "
        f"inverse friction law) in the same run "
        f"({doc['date']}, 1-min load {doc['load'][0]:.2f} at the start and "
        f"{doc['load'][1]:.2f} at the end on {doc['cpus']} cores).  Differences are relative, "
        f"against AUTO at NTST {ref}"
        + (f"; the AUTO NTST {', '.join(map(str, coarse))} column is AUTO's own mesh error"
           if coarse else "") + ".").rstrip("\n"), ""]
    head = ("| kind | atlas theta | atlas h/d | verified | AUTO theta | AUTO h/d | theta diff | "
            "h/d diff |")
    lines += [head + "".join(f" AUTO NTST {n} |" for n in coarse),
              "|---" * (8 + len(coarse)) + "|"]
    for c in cmp["cusps"]:
        a, b = c["auto"] or {}, c["atlas"]
        lines.append(f"| {c['kind']} | {b['theta']:.6f} | {b['depth']:.5f} | "
                     f"{'yes' if c['verified'] else 'no'} | {_x(a.get('theta'))}"
                     f"{' (MX)' if a.get('mx') else ''} | {_x(a.get('depth'), '.5f')} | "
                     f"{_e(c['theta_err'], 'not reached')} | {_e(c['depth_err'])} |"
                     + "".join(f" {e(v[0])}, {e(v[1])} |" if v else " - |"
                               for n, v in c["auto_ntst"].items() if int(n) in coarse))
    notes = ["(MX): AUTO's curve stops there, its Newton failing at the smallest step, without "
             "a limit point in theta; the point where it stops is compared."]
    if cmp["auto_only"]:
        notes.append("AUTO's limit points in theta with no atlas cusp (a corner of its curve "
                     "that turns it): " + "; ".join(
                         f"{k['kind']} theta {k['theta']:.5f} h/d {k['depth']:.4f}"
                         for k in cmp["auto_only"]) + ".")
    lines += ["", para(" ".join(notes)).rstrip("\n")]
    lines += ["", "| kind | theta | AUTO h/d | atlas h/d | diff |"
              + "".join(f" AUTO NTST {n} |" for n in coarse), "|---" * (5 + len(coarse)) + "|"]
    for s in cmp["sections"]:
        lines.append(f"| {s['kind']} | {s['theta']:g} | {s['auto']:.6f} | "
                     f"{_x(s['atlas'])} | {_e(s['error'], 'no atlas curve')} |"
                     + "".join(f" {_e(v)} |" for n, v in s["auto_ntst"].items()
                               if int(n) in coarse))
    checked = [x for x in cmp["sections"] if x.get("branch") and x["branch"]["depth"]]
    if checked:
        lines += ["", para(
            "Sections off by more than the goal, checked on the one-parameter branch at that "
            "theta (`granflow branch`, no extended system): " + "; ".join(
            f"{x['kind']} at {x['theta']:g} deg on {x['branch']['cells']} cells h/d "
            f"{x['branch']['depth']:.6f}, {_e(rel(x['branch']['depth'], x['atlas']))} from the "
            f"atlas's and {_e(rel(x['branch']['depth'], x['auto']))} from AUTO's" for x in checked)
            + ".").rstrip("\n")]
    ends = "; ".join(f"{c['kind']} from h/d {c['start']['depth']:.3f}: "
                     + " and ".join(f"{x['reason']} at theta {x['theta']:.4f}"
                                    for x in c["ends"]) for c in runs[-1]["curves"])
    lines += ["", para(f"AUTO's curves at NTST {ref} end: {ends}.").rstrip("\n"), ""]
    lines += ["| run | CPU [s] | wall [s] | / AUTO NTST " f"{cmp['timed_ntst']} |",
              "|---|---|---|---|"]
    timed = next(r for r in runs if r["ntst"] == cmp["timed_ntst"])
    for r in runs:
        lines.append(f"| AUTO-07p NTST {r['ntst']} ({r['points']} points) | {r['cpu_s']:.1f} | "
                     f"{r['wall_s']:.1f} | {r['cpu_s'] / timed['cpu_s']:.2f} |")
    lines.append(f"| `granflow atlas` process | {atlas['cpu_s']:.1f} | {atlas['wall_s']:.1f} | "
                 f"{cmp['cpu_ratio']:.2f} |")
    both = [c for c in cmp["cusps"] if c["auto"] and not c["auto"]["mx"] and c["verified"]]
    stops = [c for c in cmp["cusps"] if c["auto"] and c["auto"]["mx"]]
    worst_cusp = (max(c["theta_err"] for c in both), max(c["depth_err"] for c in both)) \
        if both else (None, None)
    inner = [s["error"] for s in cmp["sections"] if s["error"] is not None]
    missing = sum(s["error"] is None for s in cmp["sections"])
    verdict = [f"CPU {cmp['cpu_ratio']:.2f}x AUTO's (goal {TARGETS['cpu']:g}x: "
               f"{'met' if cmp['cpu_ratio'] <= TARGETS['cpu'] else 'missed'})"]
    if worst_cusp[0] is not None:
        verdict.append(f"the {len(both)} verified cusps AUTO reaches within "
                       f"{e(worst_cusp[0])} in theta and {e(worst_cusp[1])} in h/d "
                       f"(goal {e(TARGETS['cusp'], 0)}: "
                       f"{'met' if max(worst_cusp) <= TARGETS['cusp'] else 'missed'})")
    if stops:
        verdict.append(f"AUTO's curves stop (MX) within {e(max(c['theta_err'] for c in stops))}"
                       f" in theta of {len(stops)} cusps, without a limit point")
    verdict.append(f"{sum(c['auto'] is None and c['verified'] for c in cmp['cusps'])} verified "
                   "atlas cusps not reached by AUTO")
    if inner:
        verdict.append(f"curves at {', '.join(f'{t:g}' for t in tp.SECTIONS)} deg within "
                       f"{e(max(inner))} (goal {e(TARGETS['section'], 0)}: "
                       f"{'met' if max(inner) <= TARGETS['section'] else 'missed'})"
                       + (f", {missing} sections without an atlas curve" if missing else ""))
    lines += ["", para("Issue 23's goals: " + "; ".join(verdict) + ".").rstrip("\n")]
    if doc.get("profile"):
        p = doc["profile"]
        lines += ["", para(f"Where the atlas's time goes (`benchmarks/auto07p/atlas_profile.py`, "
                           f"{p['date']}: `{re.sub(r' --out \S+', '', p['command'])}` in one "
                           f"process under cProfile, {p['cpu_s']:.1f} s CPU with the "
                           f"profiler's overhead):").rstrip("\n"), "",
                  atlas_profile.render(p).rstrip("\n")]
    return "\n".join(lines) + "\n"


def write_report(doc: dict, path: Path = REPORT) -> None:
    """The section's block in ``path``: replaced where it stands, else appended with its title."""
    text = path.read_text() if path.exists() else ""
    block = f"<!-- numbers:{NAME} -->\n{section(doc)}<!-- /numbers:{NAME} -->\n"
    start, end = f"<!-- numbers:{NAME} -->\n", f"<!-- /numbers:{NAME} -->\n"
    if start in text and end in text:
        text = text[:text.index(start)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip("\n") + f"\n\n{TITLE}\n\n{block}"
    path.write_text(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ntst", default="100,200", help="comma-separated NTST values of AUTO, "
                    "the finest the reference (default 100,200)")
    ap.add_argument("--from", dest="lower", type=float, default=12.0, help="theta from (12)")
    ap.add_argument("--to", dest="upper", type=float, default=17.5, help="theta to (17.5)")
    ap.add_argument("--out", default=str(tp.OUT), help=f"JSON (default {tp.OUT.name})")
    ap.add_argument("--report", default=str(REPORT), help="the report (default REPORT.md)")
    ap.add_argument("--report-only", action="store_true",
                    help="only render the report's section from the JSON")
    ap.add_argument("--atlas-only", metavar="OPTIONS", nargs="?", const="",
                    help="run only the atlas (with these extra options, one string) against "
                    "AUTO's runs stored in the JSON, and print the section; nothing is "
                    "written (a quick loop while working on the atlas)")
    args = ap.parse_args(argv)
    out, report = Path(args.out), Path(args.report)
    if args.atlas_only is not None:
        return _atlas_only(args, out)
    reason = auto.missing()
    if args.report_only or reason:
        if reason:
            print(f"AUTO-07p two-parameter comparison skipped: {reason}", file=sys.stderr)
        if out.exists():
            doc = json.loads(out.read_text())
            doc["comparison"] = comparison(doc["runs"], doc["atlas"])
            write_report(doc, report)
        return 3 if reason else 0
    try:
        ntsts = sorted(int(v) for v in args.ntst.split(","))
    except ValueError:
        print(f"--ntst: {args.ntst!r} is not a list of integers", file=sys.stderr)
        return 2
    if min(ntsts) < 2 or not args.lower < tp.START < args.upper:
        print(f"--ntst values must be >= 2 and --from < {tp.START:g} < --to", file=sys.stderr)
        return 2
    params = make_parameters("smooth", "frictional-collisional", theta=tp.START)
    work = Path(tempfile.mkdtemp(prefix="granflow-auto2p-"))
    load = [os.getloadavg()[0]]
    try:
        runs = [tp.fold_curves(params, n, args.lower, args.upper, work) for n in ntsts]
    except auto.AutoError as err:
        print(f"AUTO-07p two-parameter peer failed: {err}", file=sys.stderr)
        return 1
    try:
        atlas = atlas_process(args.lower, args.upper, work / "atlas")
    except (RuntimeError, OSError, ValueError) as err:
        print(f"granflow atlas failed: {err}", file=sys.stderr)
        return 1
    doc = dict(date=time.strftime("%Y-%m-%d"), machine=platform.machine(),
               cpus=os.cpu_count(), load=load + [os.getloadavg()[0]],
               range=[args.lower, args.upper], runs=runs, atlas=_atlas_doc(atlas))
    if out.exists():            # atlas_profile.py's breakdown, dated, stays until it is rerun
        doc["profile"] = json.loads(out.read_text()).get("profile")
    out.write_text(json.dumps(doc, indent=1) + "\n")       # the measurements first
    doc["comparison"] = comparison(runs, doc["atlas"])
    branch_checks(doc["comparison"]["sections"])
    out.write_text(json.dumps(doc, indent=1) + "\n")
    write_report(doc, report)
    print(section(doc))
    return 0


def _atlas_doc(atlas: dict) -> dict:
    """The process record of :func:`atlas_process` with its result cut to the kinds AUTO
    follows: the atlas's curves, cusps, ends and sections."""
    result = atlas.pop("result")
    atlas.update(   # of the kinds AUTO follows: the atlas's curves, cusps, ends, sections
        curves=[{"kind": c["kind"], "points": [{k: p[k] for k in tp.COLUMNS}
                                               for p in c["points"]]}
                for c in result["curves"] if c["kind"] in KEYS],
        cusps=[{k: c[k] for k in ("kind", *tp.COLUMNS, "verified")}
               for c in result["cusps"] if c["kind"] in KEYS],
        ends=[{k: x[k] for k in ("kind", "curve", *tp.COLUMNS, "reason")}
              for x in result["ends"] if x["kind"] in KEYS],
        sections=[{k: x[k] for k in ("kind", *tp.COLUMNS)} for x in result["sections"]
                  if x["kind"] in KEYS],
        cells=result["cells"], degree=result["degree"], trace_mesh=result.get("trace_mesh"))
    return atlas


def _atlas_only(args, out: Path) -> int:
    """--atlas-only: the atlas now against the AUTO runs of the JSON ``out``; the section
    printed."""
    doc = json.loads(out.read_text())
    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory(prefix="granflow-atlas-") as work:
        try:
            atlas = atlas_process(doc["range"][0], doc["range"][1], Path(work) / "atlas",
                                  tuple(args.atlas_only.split()))
        except (RuntimeError, OSError, ValueError) as err:
            print(f"granflow atlas failed: {err}", file=sys.stderr)
            return 1
    doc.update(date=time.strftime("%Y-%m-%d"), load=load + [os.getloadavg()[0]],
               atlas=_atlas_doc(atlas))
    doc["comparison"] = comparison(doc["runs"], doc["atlas"])
    print(section(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
