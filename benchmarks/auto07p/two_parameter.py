"""AUTO-07p's two-parameter continuation as a peer of ``granflow atlas`` (issue 23): the curves
of the Fig 7a folds in h/d and of the mdot* extrema over theta, and their cusps.

    python benchmarks/auto07p/two_parameter.py [--ntst 100,200] [--from 12 --to 17.5]
        [--compare] [--json]

The model is ``granflow.f90`` (run.py's), with its exact state Jacobians (JAC = -1: AUTO
differences only the parameters).  The steady BVP has two free parameters, h/d (PAR(1)) and
mdot* (PAR(2), fixed by the last boundary condition); theta is PAR(21).  For each kind:

1. the one-parameter branch at theta = 15 from the thin layer (run.py's runs), principal
   parameter h/d for the folds, mdot* for the extrema: AUTO's limit points (LP) are the points
   of the kind;
2. at each LP, ISW = 2 with ICP = (p, q, theta), p the principal parameter and q the other
   free one, which carries the null vector's parameter component (at a fold in h/d the
   Jacobian in (state, mdot*) is singular, at an extremum of mdot* the one in (state, h/d)):
   AUTO generates the fold's null vector (its five steps at fixed theta end at an EP label);
3. from that label the fold curve, ICP = (theta, q, p), DS > 0 and DS < 0: theta first, so that
   AUTO's limit points on the curve are its turning points in theta, the cusps (AUTO's CP is
   for algebraic problems only).  A direction ends at its first cusp (STOP LP1: past it the
   curve is the other point of the pair born there), at theta ``--from``/``--to`` or at the h/d
   window [1, 40] (UZSTOP), or where AUTO's Newton fails at its smallest step (MX): at a corner
   of the curve, where exact locking (max(0, .) in A2 and A5) switches the Jacobian inside the
   extended system (such a corner can also turn the curve in theta, a limit point that is no
   smooth cusp).  User points (UZR) at ``SECTIONS`` give the curve's h/d at those inclinations.

The one-parameter and start runs take run.py's constants; along the curves the Newton tolerance
is 1e-9 (below it the forward-differenced parameter derivative of the null-vector equations is
noise and Newton stalls) and steps go up to 2 (the arclength holds mdot*, up to 600 here).

Output (``--out``; ``compare.py`` writes ``two_parameter.json`` next to this file): per NTST
the curves (points theta, h/d, mdot*; their ends, cusps and sections [theta, h/d]), the cusps
(theta, h/d, mdot*; a cusp reached along two curves once) and the CPU and wall times of the
AUTO processes (not of the compilation).
``compare.py`` runs this and ``granflow atlas`` side by side.  Exit codes: 0 done, 1 AUTO
failed, 2 bad input, 3 AUTO-07p or gfortran not installed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from benchmarks.auto07p import run as auto  # noqa: E402
from granflow_fem.core.parameters import Parameters, make_parameters  # noqa: E402

OUT = HERE / "two_parameter.json"
THETA = auto.PHYSICAL["theta"]
START = 15.0                                  # the inclination of Fig 7a, where curves start
WINDOW = (1.0, 40.0)                          # the h/d window (granflow atlas's default)
SECTIONS = (13.0, 14.0, 15.0, 16.0, 16.5)     # inclinations where the curves are compared
# kind -> (principal parameter of the one-parameter run, the free one carrying the null vector)
KINDS = {"depth_fold": ("depth", "mdot"), "mdot_extremum": ("mdot", "depth")}
COLUMNS = {"theta": THETA, "depth": auto.OUTPUTS["depth"], "mdot": auto.OUTPUTS["mdot"]}
LP, UZ = auto.LP, auto.UZ
SAME_CUSP = 1e-4                               # two curves' cusps closer in theta, h/d: one
CURVE_EPS, CURVE_DS_MAX = 1e-9, 2.0            # Newton tolerance and largest step on the curves


def _point(p: dict) -> dict:
    return {k: p[k] for k in COLUMNS}


def _end(points: list[dict], lower: float, upper: float) -> dict:
    """Why a direction of a fold curve ended, from its last point."""
    last = points[-1]
    kind = abs(last["type"]) % 10
    if kind == LP:
        reason = "cusp"
    elif kind == UZ and min(abs(last["theta"] - lower), abs(last["theta"] - upper)) < 1e-9:
        reason = "theta range"
    elif kind == UZ:
        reason = "h/d window"
    elif last["type"] < 0:
        reason = "MX: AUTO's Newton fails at its smallest step"
    else:
        reason = f"AUTO stopped (point type {last['type']})"
    return dict(_point(last), reason=reason)


def fold_curves(params: Parameters, ntst: int, lower: float, upper: float, work: Path) -> dict:
    """Every curve of both kinds through theta = 15 on NTST ``ntst``, its ends and cusps, and the
    AUTO time."""
    s = auto.Settings(ntst=ntst, jac=-1)
    along = replace(s, eps_newton=CURVE_EPS, ds_max=CURVE_DS_MAX)
    exe = auto.build(work)
    cpu = wall = 0.0
    steps = 0

    def run(text: str, restart: Path | None, keep: str) -> auto.Run:
        nonlocal cpu, wall, steps
        r = auto.run_auto(exe, text, work, restart, COLUMNS)
        shutil.copyfile(work / "fort.8", work / keep)
        cpu, wall, steps = cpu + r.cpu_s, wall + r.wall_s, steps + len(r.points)
        return r

    stop = {"UZSTOP": f"{{{THETA}: [{lower!r}, {upper!r}], 1: [{WINDOW[0]!r}, {WINDOW[1]!r}]}}",
            "UZR": f"{{{THETA}: {[t for t in SECTIONS if lower < t < upper and t != START]}}}",
            "STOP": "['LP1']"}
    curves = []
    for kind, (principal, carrier) in KINDS.items():
        p, q = auto.OUTPUTS[principal], auto.OUTPUTS[carrier]
        branch = run(auto.fort2(params, s, [p, q, THETA], UZSTOP=f"{{1: {WINDOW[1]!r}}}"),
                     None, f"s.{kind}")
        for fold in branch.special(LP):
            tag = f"{kind}.{fold['label']}"
            started = run(auto.fort2(params, s, [p, q, THETA], irs=fold["label"], isw=2),
                          work / f"s.{kind}", f"s.{tag}")
            label = started.points[-1]["label"]
            halves = [run(auto.fort2(params, along, [THETA, q, p], irs=label, isw=2,
                                     ds=sign * s.ds, **stop), work / f"s.{tag}",
                          f"s.{tag}.{sign:+d}").points for sign in (-1, 1)]
            points = [_point(x) for x in halves[0][::-1] + halves[1][1:]]
            curves.append({
                "kind": kind, "start": _point(fold), "points": points,
                "ends": [_end(h, lower, upper) for h in halves],
                "cusps": [_point(x) for h in halves for x in h if abs(x["type"]) % 10 == LP],
                "sections": sorted([[START, halves[1][0]["depth"]]] + [
                    [t, x["depth"]] for h in halves for x in h if abs(x["type"]) % 10 == UZ
                    for t in SECTIONS if abs(x["theta"] - t) < 1e-9])})
    cusps = []
    for c in curves:
        for cusp in c["cusps"]:
            if not any(k["kind"] == c["kind"] and abs(k["theta"] - cusp["theta"]) < SAME_CUSP
                       and abs(k["depth"] / cusp["depth"] - 1) < SAME_CUSP for k in cusps):
                cusps.append({"kind": c["kind"], **cusp})
    return dict(ntst=s.ntst, ncol=s.ncol, jac=s.jac, range=[lower, upper],
                depth_range=list(WINDOW), cpu_s=cpu, wall_s=wall, points=steps,
                curves=curves, cusps=sorted(cusps, key=lambda k: (k["kind"], k["theta"])))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ntst", default="100", help="comma-separated NTST values (default 100)")
    ap.add_argument("--from", dest="lower", type=float, default=12.0, help="theta from (12)")
    ap.add_argument("--to", dest="upper", type=float, default=17.5, help="theta to (17.5)")
    ap.add_argument("--work", help="build and run directory (default: a new temporary one)")
    ap.add_argument("--out", help="write the JSON to this file")
    ap.add_argument("--json", action="store_true", help="print the JSON")
    args = ap.parse_args(argv)
    try:
        ntsts = [int(v) for v in args.ntst.split(",")]
    except ValueError:
        print(f"--ntst: {args.ntst!r} is not a list of integers", file=sys.stderr)
        return 2
    if min(ntsts) < 2 or not args.lower < START < args.upper:
        print(f"--ntst values must be >= 2 and --from < {START:g} < --to", file=sys.stderr)
        return 2
    reason = auto.missing()
    if reason:
        print(f"AUTO-07p two-parameter peer skipped: {reason}", file=sys.stderr)
        return 3
    params = make_parameters("smooth", "frictional-collisional", theta=START)
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="granflow-auto2p-"))
    try:
        runs = [fold_curves(params, n, args.lower, args.upper, work) for n in ntsts]
    except auto.AutoError as err:
        print(f"AUTO-07p two-parameter peer failed: {err}", file=sys.stderr)
        return 1
    out = {"runs": runs}
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    if args.json:
        print(json.dumps(out, indent=1))
    for r in runs:
        print(f"NTST {r['ntst']}: {r['cpu_s']:.1f} s CPU ({r['wall_s']:.1f} wall), "
              f"{r['points']} points, {len(r['curves'])} curves; cusps "
              + ", ".join(f"{c['kind']} theta {c['theta']:.6f} h/d {c['depth']:.5f}"
                          for c in r["cusps"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
