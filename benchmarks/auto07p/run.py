"""AUTO-07p peer of granflow_fem (issue 12): the Fig 7a branch and Table 3 with exact locking.

    python benchmarks/auto07p/run.py [--ntst 50] [--ncol 4] [--sweep 25,50,100,200] [--json]

The model is ``granflow.f90`` next to this file: the steady BVP of the paper's Appendix
(A1)-(A6) in Y = y/h with exact Coulomb locking (no regularization), on Table 1's parameters
taken from ``granflow_fem.params`` (the only thing shared with the package).  It is compiled
with gfortran and linked against the objects of the Debian package ``auto-07p``
(``$AUTO_DIR/lib/*.o``, default /usr/lib/auto-07p), then run as AUTO's own executable: the
constants file on fort.2, the branch read back from fort.7 (the b-file).  That is what the ``@r`` command and the Python
CLUI of AUTO do; driving the executable directly keeps the measured time AUTO's alone.

The Fig 7a deliverable takes two AUTO runs from the same start (a uniform thin layer at
h/d = 1, which AUTO's first step corrects onto the branch at h/d = 1.056; ``first_depth``):

1. principal parameter PAR(1) = h/d: the folds are AUTO's limit points (LP) in h/d, the Table 3
   state is the user point UZR {1: 9.89}, and UZSTOP {1: 30} ends the branch at h/d = 30;
2. principal parameter PAR(2) = mdot* (a true parameter of the model, fixed by its last boundary
   condition): AUTO's limit points in mdot* are the extrema of mdot* along the same branch.

Times are the wall and CPU time of the AUTO processes (OMP_NUM_THREADS = 1, like every solver
of the benchmarks), not of the compilation.  Exit codes: 0 done, 1 AUTO failed, 2 bad input,
3 AUTO-07p or gfortran not installed (the reason on one line).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from granflow_fem.core.parameters import Parameters, make_parameters  # noqa: E402

MODEL = HERE / "granflow.f90"
TABLE3 = 9.89
END = 30.0
# PAR indices of granflow.f90
OUTPUTS = {"depth": 1, "mdot": 2, "u_slip": 3, "u_surface": 4, "T_base": 5, "holdup": 6,
           "nu_surface": 7}
PHYSICAL = {"theta": 21, "e": 22, "e_w": 23, "phi": 24, "delta": 25, "specularity": 26,
            "nu0": 27, "nu_min": 28, "Fr_star": 29, "p": 30, "n": 31, "p_f": 32,
            "k_surface": 33}
LP, UZ = 5, 4                      # AUTO's point types (|TY| in fort.7)


class AutoError(RuntimeError):
    """AUTO-07p failed or is not installed."""


def auto_dir() -> Path:
    return Path(os.environ.get("AUTO_DIR", "/usr/lib/auto-07p"))


def missing() -> str | None:
    """Why the AUTO peer cannot run here (None if it can)."""
    if shutil.which("gfortran") is None:
        return "gfortran is not installed (apt-get install gfortran)"
    if not list((auto_dir() / "lib").glob("*.o")):
        return f"AUTO-07p is not installed (no {auto_dir() / 'lib'}/*.o; apt-get install auto-07p)"
    return None


def build(work: Path) -> Path:
    """Compile granflow.f90 and link it with AUTO's objects; returns the executable."""
    reason = missing()
    if reason:
        raise AutoError(reason)
    work.mkdir(parents=True, exist_ok=True)
    exe = work / "granflow.exe"
    if exe.exists() and exe.stat().st_mtime > MODEL.stat().st_mtime:
        return exe
    objs = sorted(str(p) for p in (auto_dir() / "lib").glob("*.o"))
    for cmd in (["gfortran", "-O2", "-fopenmp", "-c", str(MODEL), "-o", "granflow.o"],
                ["gfortran", "-O2", "-fopenmp", "granflow.o", *objs, "-o", exe.name]):
        res = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
        if res.returncode != 0:
            raise AutoError(f"{' '.join(cmd[:3])} failed: {res.stderr.strip()[-400:]}")
    return exe


@dataclass
class Settings:
    """AUTO constants of one continuation (the defaults are the benchmark's)."""

    ntst: int = 50
    ncol: int = 4
    eps_newton: float = 1e-11      # EPSL = EPSU, relative Newton tolerance
    eps_special: float = 1e-9      # EPSS, relative arclength tolerance of LP/UZ location
    ds: float = 0.01
    ds_max: float = 0.5
    jac: int = 0                   # JAC: 0 all derivatives by differences, -1 exact in the state


def fort2(params: Parameters, s: Settings, icp: list[int], irs: int = 0, isw: int = 1,
          ds: float | None = None, **extra: str) -> str:
    """The AUTO constants (fort.2) of a run with continuation parameters ``icp``: from the
    model's starting guess (``irs`` 0, with Table 1's parameters) or restarted at label ``irs``
    of fort.3 (its parameters kept); ``extra`` adds constants (UZR, UZSTOP, STOP, ...)."""
    par = {i: (params.Fr_star if name == "Fr_star" else float(getattr(params, name)))
           for name, i in PHYSICAL.items()}
    return "\n".join([
        f"NDIM= 5, IPS= 4, IRS= {irs}, ILP= 1, ISP= 0, ISW= {isw}, IPLT= 0, NBC= 6, NINT= 0, "
        f"JAC= {s.jac}",
        f"ICP= {icp}",
        f"NTST= {s.ntst}, NCOL= {s.ncol}, IAD= 3, NMX= 5000, NPR= 0, MXBF= 0, IID= 2",
        "ITMX= 30, ITNW= 10, NWTN= 3",
        f"EPSL= {s.eps_newton:g}, EPSU= {s.eps_newton:g}, EPSS= {s.eps_special:g}",
        f"DS= {s.ds if ds is None else ds:g}, DSMIN= 1e-7, DSMAX= {s.ds_max:g}, IADS= 1",
        *(["PAR= {" + ", ".join(f"{i}: {v!r}" for i, v in par.items()) + "}"] if irs == 0
          else []),
        *(f"{key}= {value}" for key, value in extra.items()),
        ""])


def constants(params: Parameters, principal: str, s: Settings) -> str:
    """The AUTO constants (fort.2) of one run with ``principal`` ("depth" or "mdot") first."""
    first = OUTPUTS[principal]
    icp = [first] + [i for i in OUTPUTS.values() if i != first]
    return fort2(params, s, icp, UZR=f"{{1: {TABLE3!r}}}", UZSTOP=f"{{1: {END!r}}}")


@dataclass
class Run:
    """One AUTO run: its branch points (fort.7) and what it cost."""

    points: list[dict]
    wall_s: float
    cpu_s: float
    work: Path
    log: str = field(repr=False, default="")

    def special(self, kind: int) -> list[dict]:
        return [p for p in self.points if abs(p["type"]) == kind]


def run_auto(exe: Path, text: str, work: Path, restart: Path | None = None,
             columns: dict[str, int] = OUTPUTS) -> Run:
    """Run the AUTO executable with constants ``text`` in ``work``, restarting from the
    solutions file ``restart`` (a fort.8 kept, copied to fort.3); parse fort.7 (``columns``
    as in parse_branch)."""
    (work / "fort.2").write_text(text)
    if restart is not None:
        shutil.copyfile(restart, work / "fort.3")
    for name in ("fort.7", "fort.8", "fort.9"):
        (work / name).unlink(missing_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([str(exe)], cwd=work, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if res.returncode != 0:
        raise AutoError(f"AUTO exited with {res.returncode}: {res.stderr.strip()[-400:]}")
    points = parse_branch(work / "fort.7", columns)
    if not points:
        raise AutoError(f"AUTO wrote no branch points: {res.stdout.strip()[-400:]}")
    return Run(points, wall, cpu, work, res.stdout)


def parse_branch(path: Path, columns: dict[str, int] = OUTPUTS) -> list[dict]:
    """The points of a fort.7 (b-file): type, label and the PAR columns by name
    (``columns``: name -> PAR index)."""
    points, names = [], None
    for line in path.read_text().splitlines():
        cols = line.split()
        if not cols:
            continue
        if cols[0] == "0":
            if len(cols) > 1 and cols[1] == "PT":        # names such as "MAX U(1)" hold a space
                names = re.split(r"\s{2,}", line.strip())[4:]
            continue
        if names is None:
            continue
        par = dict(zip(names, map(float, cols[4:])))
        points.append({"type": int(cols[2]), "label": int(cols[3]),
                       **{key: par[f"PAR({i})"] for key, i in columns.items()}})
    return points


def fig7a(params: Parameters, s: Settings = Settings(), work: Path | None = None) -> dict:
    """The Fig 7a deliverable: the branch h/d 1 -> 30, its folds in h/d and its mdot* extrema
    (two AUTO runs), and the Table 3 state at h/d = 9.89."""
    work = work or Path(tempfile.mkdtemp(prefix="granflow-auto07p-"))
    exe = build(work)
    by_depth = run_auto(exe, constants(params, "depth", s), work)
    by_mdot = run_auto(exe, constants(params, "mdot", s), work)
    folds = sorted((p["depth"] for p in by_depth.special(LP)), reverse=True)
    ext = sorted(by_mdot.special(LP), key=lambda p: -p["mdot"])
    t3 = [p for p in by_depth.special(UZ) if abs(p["depth"] - TABLE3) < 1e-6]
    last = by_depth.points[-1]
    if len(folds) != 2 or len(ext) != 2 or not t3 or not abs(last["depth"] - END) <= 1e-6:
        raise AutoError(f"AUTO at NTST {s.ntst}: {len(folds)} folds, {len(ext)} mdot* extrema, "
                        f"Table 3 point {'found' if t3 else 'missing'}, branch ends at h/d = "
                        f"{last['depth']:.6g}")
    return dict(
        ntst=s.ntst, ncol=s.ncol, wall_s=by_depth.wall_s + by_mdot.wall_s,
        cpu_s=by_depth.cpu_s + by_mdot.cpu_s, runs_wall_s=[by_depth.wall_s, by_mdot.wall_s],
        points=len(by_depth.points), points_mdot_run=len(by_mdot.points),
        first_depth=by_depth.points[1]["depth"],
        folds=folds, extrema={"max": {k: ext[0][k] for k in ("mdot", "depth")},
                              "min": {k: ext[1][k] for k in ("mdot", "depth")}},
        table3={k: t3[0][k] for k in ("mdot", "u_surface", "u_slip", "T_base", "holdup",
                                      "nu_surface")},
        table3_label=t3[0]["label"], work=str(work))


def deliverable_values(r: dict) -> dict:
    """The scalar results of one fig7a() by name (folds, extrema, Table 3)."""
    return {"fold_upper": r["folds"][0], "fold_lower": r["folds"][1],
            "mdot_max": r["extrema"]["max"]["mdot"], "mdot_min": r["extrema"]["min"]["mdot"],
            "mdot_max_depth": r["extrema"]["max"]["depth"],
            "mdot_min_depth": r["extrema"]["min"]["depth"],
            **{f"table3_{k}": v for k, v in r["table3"].items()}}


def sweep(params: Parameters, ntsts: list[int], ncol: int = 4, work: Path | None = None,
          reference: dict | None = None) -> dict:
    """fig7a() at each NTST and the relative error of each deliverable value against
    ``reference`` (deliverable_values() of an exact solution), by default the finest run.

    No Richardson extrapolation: near the locking point Y_L the velocity profile is only C1
    (gamma has a corner), so the collocation error depends on where Y_L falls in its mesh
    interval and does not fall like a power of NTST there (measured: Table 3 mdot* moves
    by -5e-7 from NTST 400 to 800 after +1e-8 from 200 to 400)."""
    work = work or Path(tempfile.mkdtemp(prefix="granflow-auto07p-"))
    runs = [fig7a(params, Settings(ntst=n, ncol=ncol), work) for n in ntsts]
    for r in runs:
        r["values"] = deliverable_values(r)
    ref = reference or runs[-1]["values"]
    for r in runs:
        score(r, ref)
    return dict(runs=runs, reference=ref,
                reference_is="given" if reference else f"NTST {ntsts[-1]}")


def score(r: dict, ref: dict) -> None:
    """Relative errors of a fig7a() result against ``ref`` (deliverable values by name)."""
    v = r["values"]
    r["error"] = {k: abs(v[k] / ref[k] - 1) for k in v if k in ref}
    r["fold_err"] = max(r["error"][k] for k in ("fold_upper", "fold_lower"))
    r["extremum_err"] = max(r["error"][k] for k in ("mdot_max", "mdot_min"))
    r["max_error"] = max(r["fold_err"], r["extremum_err"], r["error"]["table3_mdot"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ntst", type=int, default=50, help="mesh intervals (default 50)")
    ap.add_argument("--ncol", type=int, default=4, help="collocation points per interval (2-7)")
    ap.add_argument("--sweep", help="comma-separated NTST values: errors against the finest")
    ap.add_argument("--work", help="build and run directory (default: a new temporary one)")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args(argv)
    try:
        ntsts = [int(v) for v in args.sweep.split(",")] if args.sweep else None
    except ValueError:
        print(f"--sweep: {args.sweep!r} is not a list of integers", file=sys.stderr)
        return 2
    if args.ntst < 2 or not 2 <= args.ncol <= 7 or (ntsts and (len(ntsts) < 2 or min(ntsts) < 2)):
        print("--ntst must be >= 2, --ncol in 2..7, --sweep at least two values >= 2",
              file=sys.stderr)
        return 2
    reason = missing()
    if reason:
        print(f"AUTO-07p peer skipped: {reason}", file=sys.stderr)
        return 3
    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    work = Path(args.work) if args.work else None
    try:
        if ntsts:
            out = sweep(params, ntsts, args.ncol, work)
        else:
            out = fig7a(params, Settings(ntst=args.ntst, ncol=args.ncol), work)
    except AutoError as err:
        print(f"AUTO-07p peer failed: {err}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for r in out["runs"] if ntsts else [out]:
        v = deliverable_values(r)
        print(f"NTST {r['ntst']:4d} NCOL {r['ncol']}: {r['wall_s']:.3f} s wall "
              f"({r['cpu_s']:.3f} cpu), {r['points']} + {r['points_mdot_run']} points; folds "
              f"h/d {v['fold_upper']:.8f} {v['fold_lower']:.8f}; mdot* max {v['mdot_max']:.8f} "
              f"(h/d {v['mdot_max_depth']:.5f}) min {v['mdot_min']:.8f} "
              f"(h/d {v['mdot_min_depth']:.5f}); Table 3 mdot* {v['table3_mdot']:.8f} "
              f"u_L* {v['table3_u_surface']:.8f} u_sl* {v['table3_u_slip']:.8f} "
              f"T0* {v['table3_T_base']:.8f}"
              + (f"; max error {r['max_error']:.1e}" if ntsts else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
