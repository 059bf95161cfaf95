"""Where the CPU time of ``granflow atlas`` goes (issue 23): the command run in this process
under cProfile (CPU clock), its time split by stage and by kind of work (PETSc's event log for
the counts: its times are wall clock).

    python benchmarks/auto07p/atlas_profile.py [--from 12 --to 17.5] [-- ATLAS OPTIONS]

Stages (cumulative, each call counted once): building the systems (forms), the seed branches,
tracing the curves (locating each turn on them included), the cusp checks on one-parameter
branches, the coverage checks of seeds (all on the trace mesh), the cusps and curve ends
solved again on the fine mesh (its systems built at the first), the sections, Table 3.  Kinds of work: MUMPS LU
factorizations and solves (the own time of the functions that call PETSc), finite-element
assembly (dolfinx), form compilation,
and the rest (Python).  cProfile's own overhead inflates the Python part: the whole-process
time is compare.py's.  Writes the breakdown under "profile" into ``two_parameter.json``
(compare.py's section renders it) unless --no-write.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from benchmarks.auto07p import two_parameter as tp  # noqa: E402

# stage -> the (file suffix, function) pairs whose cumulative time it is
STAGES = {"systems (forms)": [("app/atlas.py", "_atlas")],
          "seed branches": [("atlas/map.py", "seeds_at")],
          "tracing the curves": [("atlas/tracing.py", "trace")],
          "  of which locating turns": [("atlas/cusps.py", "cusp_at")],
          "cusp checks (branches)": [("atlas/cusps.py", "verify")],
          "seed coverage": [("atlas/map.py", "covered")],
          "fine mesh: cusps (its systems built)": [("atlas/map.py", "_fine_cusp")],
          "fine mesh: curve ends": [("atlas/map.py", "_fine_end")],
          "sections (fine mesh)": [("atlas/map.py", "section")],
          "Table 3": [("app/atlas.py", "_table3")],
          "outputs (tables, map)": [("io/atlas.py", "write_atlas"), ("io/atlas.py", "regime_map")]}
ASSEMBLY = ("_assemble_vector_array", "_assemble_matrix_csr", "assemble_scalar")
# the Python functions that call into PETSc (MUMPS factorizations and solves, SNES): their own
# time is PETSc's (petsc4py's calls are not profiled apart)
PETSC_CALLERS = {"solvers/extended.py": ("factor", "solve", "mult"),
                 "solvers/bordered.py": ("solve", "solve_linear"),
                 "solvers/continuation.py": ("_solve", "_mult_transpose")}
PETSC_EVENTS = ("MatLUFactorSym", "MatLUFactorNum", "MatSolve")


def _cumulative(stats: dict, suffix: str, name: str) -> float:
    return sum(v[3] for k, v in stats.items() if k[2] == name and k[0].endswith(suffix))


def profile(argv: list[str]) -> dict:
    """The breakdown of ``granflow atlas`` with ``argv``."""
    from granflow_fem.app.main import _main     # first: it loads PETSc's libraries
    from petsc4py import PETSc

    PETSc.Log.begin()
    prof = cProfile.Profile(time.process_time)
    t0 = time.process_time()
    prof.enable()
    status = _main(["atlas", *argv])
    prof.disable()
    cpu = time.process_time() - t0
    if status != 0:
        raise RuntimeError(f"granflow atlas exited with {status}")
    stats = pstats.Stats(prof).stats
    total = max(v[3] for v in stats.values())
    stages = {k: sum(_cumulative(stats, *w) for w in where) for k, where in STAGES.items()}
    events = {e: PETSc.Log.Event(e).getPerfInfo() for e in PETSC_EVENTS}
    lu = sum(v[2] for k, v in stats.items() for suffix, names in PETSC_CALLERS.items()
             if k[0].endswith(suffix) and k[2] in names)
    assembly = sum(v[3] for k, v in stats.items() if k[2] in ASSEMBLY
                   and k[0].endswith("dolfinx/fem/assemble.py"))
    forms = _cumulative(stats, "dolfinx/fem/forms.py", "form")
    work = {"PETSc (MUMPS LU factorizations and solves, SNES)": lu, "assembly (dolfinx)": assembly,
            "form compilation": forms}
    work["rest (Python, numpy)"] = total - sum(work.values())
    return {"command": "granflow atlas " + " ".join(argv), "cpu_s": cpu, "profiled_s": total,
            "stages": stages, "work": work,
            "petsc": {e: {"count": int(v["count"]), "time_s": v["time"]}
                      for e, v in events.items()}}


def render(p: dict) -> str:
    """The breakdown as two markdown tables."""
    total = p["profiled_s"]
    lines = ["| stage | CPU [s] | share |", "|---|---|---|"]
    lines += [f"| {k} | {v:.1f} | {100 * v / total:.0f} % |" for k, v in p["stages"].items()]
    lines += ["", "| work | CPU [s] | share |", "|---|---|---|"]
    lines += [f"| {k} | {v:.1f} | {100 * v / total:.0f} % |" for k, v in p["work"].items()]
    counts = ", ".join(f"{e} {v['count']}" for e, v in p["petsc"].items())
    return "\n".join(lines) + f"\n\nPETSc event counts: {counts}.\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--from", dest="lower", type=float, default=12.0, help="theta from (12)")
    ap.add_argument("--to", dest="upper", type=float, default=17.5, help="theta to (17.5)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("extra", nargs="*", help="more options of granflow atlas (after --)")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with tempfile.TemporaryDirectory(prefix="granflow-atlas-profile-") as work:
        p = profile(["--from", f"{args.lower:g}", "--to", f"{args.upper:g}", "--out",
                     str(Path(work) / "atlas"), *args.extra])
    p["date"] = time.strftime("%Y-%m-%d")
    print(render(p))
    if not args.no_write and tp.OUT.exists():
        doc = json.loads(tp.OUT.read_text())
        doc["profile"] = p
        tp.OUT.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
