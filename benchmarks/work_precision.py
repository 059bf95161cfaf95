"""Work-precision benchmarks of granflow_fem against the exact model, the collocation peer and
AUTO-07p (issues 5, 9, 12).

Run ``make bench`` (or ``.venv/bin/python benchmarks/work_precision.py [--quick]``).  Writes
``benchmarks/REPORT.md``, ``benchmarks/results.json`` and the plots ``benchmarks/*.png``.

Every error is against the exact model (Coulomb friction with exact locking, eps -> 0, mesh -> 0):
Table 3 from the collocation peer with exact locking (benchmarks/peer_bvp.py, ``exact=True``),
the Fig 7a folds and mdot* extrema from the AUTO-07p peer at its finest NTST
(benchmarks/auto07p; the collocation peer where AUTO-07p is not installed).  granflow's errors
are split into discretization (against the same friction law and eps on a 4x finer mesh) and
regularization (that finer mesh against the exact model), for both friction laws.

What is measured (smooth plane, 15 deg; Table 3 point h/d = 9.89, frictional-collisional):

1. Steady work-precision.  For P1/P2, several cell counts and gradings: the error in mdot* and
   in the profiles (nu, u*, T* in the mass coordinate, max-norm relative to the exact max),
   and the wall time of
     - a *warm* solve: Newton at h/d = 9.89 from the converged state at h/d = 9.79, plus
       evaluate(); min over repeats after a warm-up; the same from h/d = 9.49;
     - a solve from the explicit locked-flow solution (analytic.locked_flow) as initial guess;
     - a *cold* solve: SteadyStates.solve("depth", 9.89), after the first (JIT) call.
   The exact collocation peer at several solve_bvp tolerances.
2. Whole branch: Fig 7a from h/d = 1 to 30 with both folds and both mdot* extrema located, for
   the package defaults of both laws and for discretizations / step policies chosen for 1e-6;
   the exact collocation peer's branch (Brent on its folds); `granflow branch --from 1 --to 30`
   as a process side by side with AUTO-07p's two-run deliverable (the ratio of issue 12), and
   AUTO-07p's NTST sweep.
3. Peer against FE point by point along the branches of Fig 6a (collisional) and Fig 7a
   (regularized law in both solvers).
4. cProfile of the hot path (branch trace, warm steady solve).
5. Transient benchmarks: see ``transient_section``.

Nothing here changes the package: discretization, step policy (Continuation.control,
Continuation.refine_tol) and PETSc options are public knobs.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import cProfile
import json
import math
import platform
import pstats
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks.auto07p import run as auto07p  # noqa: E402
from benchmarks.peer_bvp import PeerBVP, PeerError, PeerState  # noqa: E402
from granflow_fem.physics import analytic  # noqa: E402
from granflow_fem.chute.refine import solve_to_tolerance
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.core.errors import NoSteadyState  # noqa: E402
from granflow_fem.solvers.continuation import Point  # noqa: E402
from granflow_fem.discretize.model import Discretization  # noqa: E402
from granflow_fem.core.parameters import make_parameters  # noqa: E402
from granflow_fem.core.errors import ConvergenceError  # noqa: E402

TABLE3 = 9.89
NEIGHBOUR = 9.79                 # a nearby state: Newton from it takes 4 iterations
FAR_NEIGHBOUR = 9.49             # one continuation step of the package's branch trace there
FIELDS = ("nu", "u_star", "T")
XI_SAMPLES = np.unique(np.concatenate([np.linspace(0.0, 1.0, 2001),
                                       np.geomspace(1e-7, 1e-2, 300)]))


def load() -> float:
    return os.getloadavg()[0]


def best_time(fn, repeats: int, warmup: int = 1) -> tuple[float, float]:
    """(wall, cpu): the minima over ``repeats`` timed calls after ``warmup`` untimed ones.

    The CPU time of this process is reported next to the wall time because the machine is
    shared: when other jobs hold the cores, wall time includes the time spent descheduled,
    while the process CPU time stays close to the wall time of an idle machine (every solver
    here is single-threaded; BLAS threads are pinned to 1 at the top of this file).
    """
    for _ in range(warmup):
        fn()
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


# --- FE helpers -------------------------------------------------------------------------------
def fix_parameter(sys_, value: float) -> None:
    """Close the bordered system by 'parameter = value' (the arclength row)."""
    sys_.arclength[:] = 0.0
    sys_.arclength[-1] = 1.0
    sys_.arclength_rhs = value


def fe_fields(model, xi: np.ndarray) -> dict:
    """nu, u*, T* at xi from the FE state: the unknowns (z, u~, s) interpolated cell-wise with the
    element's own Lagrange basis (P1 or P2, equispaced nodes), then transformed."""
    deg = model.disc.degree
    xs = model.xi
    out = {}
    verts = xs[::deg]
    cell = np.clip(np.searchsorted(verts, xi, side="right") - 1, 0, len(verts) - 2)
    t = (xi - verts[cell]) / (verts[cell + 1] - verts[cell])
    nodes = np.linspace(0.0, 1.0, deg + 1)
    basis = []
    for j in range(deg + 1):
        b = np.ones_like(t)
        for k in range(deg + 1):
            if k != j:
                b *= (t - nodes[k]) / (nodes[j] - nodes[k])
        basis.append(b)
    vals = []
    for name in ("z", "u", "lnT"):
        f = model.w.x.array[model.dofs[name]]
        vals.append(sum(basis[j] * f[deg * cell + j] for j in range(deg + 1)))
    z, u, lnT = vals
    depth = model.evaluate()["depth"]
    out["nu"] = model.nu0 / (1.0 + np.exp(-z))
    out["u_star"] = u / math.sqrt(depth * model.params.B)
    out["T"] = np.exp(lnT)
    return out


def peer_fields(peer: PeerBVP, st: PeerState, xi: np.ndarray) -> dict:
    Y = np.linspace(0.0, 1.0, 200001)
    pr = peer.profiles(st, Y)
    return {k: np.interp(xi, pr["xi"], pr[k]) for k in FIELDS}


def profile_error(f: dict, ref: dict) -> float:
    return max(float(np.max(np.abs(f[k] - ref[k])) / np.max(np.abs(ref[k]))) for k in FIELDS)


def fe_solve_depth(chute: SteadyStates, depth: float, near_mdot: float | None = None):
    sol = chute.solve("depth", depth, near_mdot=near_mdot)
    sys_, _ = chute.system("depth")
    return sol, sys_.get()


def fe_refine(params, coarse: SteadyStates, disc: Discretization, depth: float) -> SteadyStates:
    """A SteadyStates on ``disc`` at ``depth``, started from the coarse solution interpolated in xi (a
    cold start on a very fine mesh would walk the whole S-curve)."""
    fine = SteadyStates(params, disc)
    m, c = fine.model, coarse.model
    xs = np.linspace(0, 1, 20001)
    f = fe_fields(c, xs)
    A = c.evaluate()["depth"]
    scale = math.sqrt(A * params.B)
    m.set_state(lambda x: np.interp(x, xs, f["nu"]), lambda x: np.interp(x, xs, f["u_star"]) * scale,
                lambda x: np.interp(x, xs, f["T"]))
    for name in ("H", "nu_s", "depth"):
        m.set_scalar(name, c.scalar(name))
    sys_, cont = fine.system("depth")
    cont.solve_at(sys_.get(), depth)
    return fine


def locked_guess(chute: SteadyStates, params, depth: float) -> np.ndarray:
    """The bordered-system unknowns of the explicit locked-flow solution (Appendix A9-A22):
    uniform nu, T* = T0* exp(-2 lambda Y/3) (A13), u* rising from u_sl* to u_L* over Y_L."""
    lf = analytic.locked_flow(params, depth)
    m = chute.model
    nu, lam, Y_L = lf["nu_mean"], lf["lambda"], lf["Y_L"]
    scale = math.sqrt(depth * params.B)
    m.set_state(lambda x: 0 * x + nu,
                lambda x: scale * (lf["u_surface"] - (lf["u_surface"] - lf["u_slip"])
                                   * np.exp(-3.0 * x / Y_L)),
                lambda x: lf["T_base"] * np.exp(-2.0 * lam * x / 3.0))
    m.set_scalar("H", depth * nu)
    m.set_scalar("nu_s", nu)
    m.set_scalar("depth", depth)
    sys_, _ = chute.system("depth")
    X = sys_.get()
    X[-1] = depth
    return X


# --- 1. steady work-precision -------------------------------------------------------------------
def steady_fe(params, configs, ref, exact, repeats, log) -> list[dict]:
    """FE rows: errors against the exact model (``exact``: values and fields) and, as their
    discretization part, against ``ref`` (the same law and eps on a 4x finer mesh)."""
    rows = []
    for deg, cells, grading, timed_cold in configs:
        disc = Discretization(cells=cells, degree=deg, grading=grading)
        row = dict(solver=f"FE P{deg}", degree=deg, cells=cells, grading=grading,
                   friction=params.friction)
        chute = SteadyStates(params, disc)
        t0 = time.perf_counter()
        try:
            sol, X = fe_solve_depth(chute, TABLE3)
        except (ConvergenceError, NoSteadyState) as err:
            log(f"  {row['solver']} {cells} cells grading {grading:g}: FAILED {err}")
            row["failed"] = str(err)
            rows.append(row)
            continue
        row["first_call_s"] = time.perf_counter() - t0
        sys_, cont = chute.system("depth")
        m = chute.model
        row["mdot"] = sol.values["mdot"]
        row["mdot_err"] = abs(sol.values["mdot"] / exact["values"]["mdot"] - 1.0)
        row["mdot_err_disc"] = abs(sol.values["mdot"] / ref["mdot"] - 1.0)
        fields = fe_fields(m, XI_SAMPLES)
        row["profile_err"] = profile_error(fields, exact["fields"])
        row["profile_err_disc"] = profile_error(fields, ref["fields"])
        row["unknowns"] = sys_.m
        # from nearby states (a previous solve, a continuation step)
        for key, depth in (("warm", NEIGHBOUR), ("far", FAR_NEIGHBOUR)):
            fix_parameter(sys_, depth)
            Xn = X.copy()
            Xn[-1] = depth
            sys_.solve(Xn)
            Xn = sys_.get()
            Xn[-1] = TABLE3

            def warm(Xn=Xn):
                fix_parameter(sys_, TABLE3)
                its = sys_.solve(Xn)
                m.evaluate()
                return its
            row[f"{key}_its"] = warm()
            row[f"{key}_s"], row[f"{key}_cpu_s"] = best_time(warm, repeats)
            row[f"{key}_mdot_err"] = abs(m.evaluate()["mdot"] / exact["values"]["mdot"] - 1.0)
        # explicit locked flow as the initial guess
        try:
            Xl = locked_guess(chute, params, TABLE3)

            def from_locked():
                fix_parameter(sys_, TABLE3)
                its = sys_.solve(Xl)
                m.evaluate()
                return its
            row["locked_its"] = from_locked()
            row["locked_s"], row["locked_cpu_s"] = best_time(from_locked, repeats)
            row["locked_mdot_err"] = abs(m.evaluate()["mdot"] / exact["values"]["mdot"] - 1.0)
        except (ConvergenceError, ValueError) as err:
            row["locked_error"] = str(err)
        if timed_cold:
            row["cold_s"], row["cold_cpu_s"] = best_time(
                lambda: SteadyStates(params, disc).solve("depth", TABLE3), 1, 0)
        log(f"  {params.friction} {row['solver']} {cells:4d} cells grading {grading:g}: mdot err "
            f"{row['mdot_err']:.2e} (discretization {row['mdot_err_disc']:.2e}), "
            f"profile err {row['profile_err']:.2e}, warm {1e3 * row['warm_s']:.2f} ms "
            f"(cpu {1e3 * row['warm_cpu_s']:.2f}) "
            f"({row['warm_its']} its), locked {1e3 * row.get('locked_s', math.nan):.2f} ms, "
            f"cold {row.get('cold_s', math.nan):.2f} s")
        rows.append(row)
    return rows


def steady_peer(params, tols, exact, repeats, log) -> list[dict]:
    """The collocation peer with exact locking at several tolerances, against the exact values."""
    rows = []
    for tol in tols:
        peer = PeerBVP(params, tol=tol, exact=True, max_nodes=100000)
        row = dict(solver="peer", tol=tol)
        t0, c0 = time.perf_counter(), time.process_time()
        br = peer.branch(TABLE3 * 1.05)
        st = peer.on_branch_at_depth(br, TABLE3)
        row["cold_s"], row["cold_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        row["branch_points"] = len(br)
        row["mdot"] = st.values["mdot"]
        row["mdot_err"] = abs(st.values["mdot"] / exact["values"]["mdot"] - 1.0)
        row["profile_err"] = profile_error(peer_fields(peer, st, XI_SAMPLES), exact["fields"])
        row["nodes"] = st.nodes
        near = peer.on_branch_at_depth(br, NEIGHBOUR)
        row["warm_s"], row["warm_cpu_s"] = best_time(lambda: peer.at_depth(near, TABLE3), repeats)
        log(f"  peer tol {tol:.0e}: mdot err {row['mdot_err']:.2e}, profile err "
            f"{row['profile_err']:.2e}, nodes {st.nodes}, warm {1e3 * row['warm_s']:.1f} ms "
            f"(cpu {1e3 * row['warm_cpu_s']:.1f}), "
            f"cold {row['cold_s']:.2f} s")
        rows.append(row)
    return rows


# --- 2. branches --------------------------------------------------------------------------------
def fe_branch(params, disc, ds_max=None, refine_tol=None, runs=1):
    """Trace 1..30; returns (best time, points, events) after a warm-up of the forms."""
    result = {}

    def run():
        chute = SteadyStates(params, disc)
        _, cont = chute.system("depth")
        if ds_max is not None:
            cont.control.ds_max = ds_max
        if refine_tol is not None:
            cont.refine_tol = refine_tol
        pts, events = [], []
        try:
            for item in chute.branch(1.0, 30.0):
                if isinstance(item, Point):
                    pts.append(item.values)
                else:
                    events.append(dict(kind=item.kind, depth=item.point.values["depth"],
                                       mdot=item.point.values["mdot"]))
            result["stop"] = "left [1, 30]"
        except ConvergenceError as err:
            result["stop"] = str(err)
        result["points"], result["events"] = pts, events
    SteadyStates(params, disc).solve("depth", 1.0)   # JIT of these forms
    t = best_time(run, runs, 0)
    return t, result


def peer_branch(params, tol, upper=30.0, xatol=1e-7, exact=True):
    peer = PeerBVP(params, tol=tol, exact=exact, max_nodes=100000)
    t0, c0 = time.perf_counter(), time.process_time()
    br = peer.branch(upper)
    events = []
    for key, kinds in (("depth", ("max", "min")), ("mdot", ("max", "min"))):
        for kind in kinds:
            st = peer.locate(br, key, kind, xatol=xatol)
            if st is not None:
                events.append(dict(kind="fold" if key == "depth" else kind, depth=st.A,
                                   mdot=st.values["mdot"], extremum_of=key, which=kind))
    return (time.perf_counter() - t0, time.process_time() - c0), br, events, peer


def fold_errors(events, ref_events) -> dict:
    def pick(ev):
        folds = sorted((e["depth"] for e in ev if e["kind"] == "fold"), reverse=True)
        ext = {e["kind"]: e["mdot"] for e in ev if e["kind"] in ("max", "min")}
        return folds, ext
    f, e = pick(events)
    rf, re_ = pick(ref_events)
    out = {"folds": f}
    if len(f) == len(rf) == 2:
        out["fold_err"] = max(abs(a / b - 1) for a, b in zip(f, rf))
    if set(e) == set(re_) == {"max", "min"}:
        out["extremum_err"] = max(abs(e[k] / re_[k] - 1) for k in e)
    return out


# --- the exact (eps -> 0) model and AUTO-07p (issues 9, 12) ----------------------------------
TABLE3_KEYS = ("mdot", "u_surface", "u_slip", "T_base")
AUTO_NTST = (25, 50, 100, 200, 400, 800)
AUTO_TIMED_NTST = 50
DELIVERABLE = (3, 35)            # degree and cells of a cheap mesh whose folds and extrema
                                 # meet 1e-6 (P3 35 cells: 1.9e-7; P2 needs 75 cells: 6e-7)
BRANCH_TOLS = (1e-3, 1e-4, 1e-6)


def exact_table3(params) -> dict:
    """Table 3 of the exact model: the collocation peer with exact locking (solve_bvp's
    residual control refines around the locking corner; tol 1e-6 -> 1e-7 moves mdot* 2e-11)."""
    peer = PeerBVP(params, tol=1e-6, exact=True, max_nodes=100000)
    st = peer.on_branch_at_depth(peer.branch(TABLE3 * 1.05), TABLE3)
    return dict(values={k: st.values[k] for k in TABLE3_KEYS}, nodes=st.nodes,
                fields=peer_fields(peer, st, XI_SAMPLES))


def exact_events(values: dict) -> list[dict]:
    """Fold and extremum events (the fold_errors() form) from deliverable values by name."""
    return [dict(kind="fold", depth=values["fold_upper"]),
            dict(kind="fold", depth=values["fold_lower"]),
            dict(kind="max", mdot=values["mdot_max"]), dict(kind="min", mdot=values["mdot_min"])]


def auto_section(params, table3: dict, repeats: int, log) -> dict:
    """AUTO-07p's Fig 7a deliverable: NTST sweep (NCOL 4) and the NTST-50 run timed
    (min of ``repeats``).  Folds and extrema against AUTO's finest NTST, Table 3 against
    ``table3`` (the exact values by name)."""
    reason = auto07p.missing()
    if reason:
        log(f"AUTO-07p part skipped: {reason}")
        return dict(skipped=reason)
    work = Path(tempfile.mkdtemp(prefix="granflow-auto07p-"))
    try:
        sw = auto07p.sweep(params, list(AUTO_NTST), work=work)
        ref = dict(sw["reference"], **{f"table3_{k}": v for k, v in table3.items()})
        for r in sw["runs"]:
            auto07p.score(r, ref)
            log(f"  AUTO NTST {r['ntst']}: {r['cpu_s']:.2f} s cpu ({r['wall_s']:.2f} wall), "
                f"{r['points']} + {r['points_mdot_run']} points, fold err {r['fold_err']:.1e}, "
                f"extremum err {r['extremum_err']:.1e}, Table 3 mdot* err "
                f"{r['error']['table3_mdot']:.1e}")
        timed = [auto07p.fig7a(params, auto07p.Settings(ntst=AUTO_TIMED_NTST), work)
                 for _ in range(repeats)]
    except auto07p.AutoError as err:
        log(f"AUTO-07p part failed: {err}")
        return dict(skipped=f"AUTO-07p failed: {err}")
    shutil.rmtree(work, ignore_errors=True)
    best = dict(next(r for r in sw["runs"] if r["ntst"] == AUTO_TIMED_NTST))
    best.update(cpu_s=min(r["cpu_s"] for r in timed), wall_s=min(r["wall_s"] for r in timed))
    return dict(sweep=sw["runs"], reference=ref, reference_is=sw["reference_is"], timed=best)


def granflow_cli_steady(friction: str) -> dict:
    """`granflow steady --depth 9.89 --json` with its defaults and --friction: the Table 3 values."""
    exe = Path(sys.executable).with_name("granflow")
    res = subprocess.run([str(exe), "steady", "--depth", str(TABLE3), "--friction", friction,
                          "--json"], capture_output=True, text=True)
    if res.returncode != 0:
        return dict(failed=res.stderr.strip()[-300:])
    out = json.loads(res.stdout)
    return {k: out[k] for k in TABLE3_KEYS}


def _process_cpu(cmd: list[str]) -> tuple[float, float, subprocess.CompletedProcess]:
    """CPU and wall time of ``cmd`` run as a new process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, wall, res


def bare_import(repeats: int) -> dict:
    """The floor of any granflow process: `python -c "import dolfinx_solver, dolfinx"`."""
    cmd = [sys.executable, "-c", "import dolfinx_solver, dolfinx"]
    runs = [_process_cpu(cmd)[:2] for _ in range(repeats + 1)][1:]
    return dict(cpu_s=min(r[0] for r in runs), wall_s=min(r[1] for r in runs))


def granflow_cli_branch(friction: str, exact: list[dict], repeats: int, log,
                        extra: tuple[str, ...] = ()) -> dict:
    """`granflow branch --from 1 --to 30 --friction FRICTION EXTRA...` as a new process: wall
    and CPU time (min of ``repeats`` after one untimed run), points, fold and extremum errors
    against ``exact``, and the JSON's cells and error_estimate."""
    exe = Path(sys.executable).with_name("granflow")
    with tempfile.TemporaryDirectory() as tmp:
        csv_path = Path(tmp) / "branch.csv"
        cmd = [str(exe), "branch", "--from", "1", "--to", "30", "--friction", friction,
               *extra, "--out", str(csv_path), "--json"]
        best = None
        setting = " ".join(("--friction", friction) + extra)
        for i in range(repeats + 1):
            csv_path.unlink(missing_ok=True)
            cpu, wall, res = _process_cpu(cmd)
            if res.returncode != 0:
                log(f"  granflow branch {setting} failed: {res.stderr.strip()[-300:]}")
                return dict(failed=res.stderr.strip()[-300:], friction=friction, setting=setting)
            if (i or not repeats) and (best is None or cpu < best["cpu_s"]):
                best = dict(cpu_s=cpu, wall_s=wall)
        out = json.loads(res.stdout)
        points = len(csv_path.read_text().splitlines()) - 1
    events = ([dict(kind="fold", depth=f["depth"]) for f in out["folds"]]
              + [dict(kind=e["kind"], mdot=e["mdot"]) for e in out["mdot_extrema"]])
    row = dict(friction=friction, setting=setting, points=points, solve_s=out.get("wall_time_s"),
               cells=out.get("cells"), degree=out.get("degree"),
               error_estimate=out.get("error_estimate"), **best,
               **fold_errors(events, exact))
    log(f"  granflow branch {setting}: {row['cpu_s']:.2f} s cpu "
        f"({row['wall_s']:.2f} wall), {points} points, fold err {fmt(row.get('fold_err'))}, "
        f"extremum err {fmt(row.get('extremum_err'))}")
    return row


def inprocess_row(rows: list[dict], cli: dict) -> dict | None:
    """The in-process FE row of the setting of a CLI row (defaults or --cells N)."""
    want = "package" if "--cells" not in cli["setting"] else \
        f"P{cli.get('degree', 2)} {cli.get('cells')} cells"
    return next((r for r in rows if r["solver"] == "FE" and r["friction"] == cli["friction"]
                 and r["setting"].startswith(want)), None)


COLD_CASES = (("smooth", "frictional-collisional", 15.0), ("rough", "frictional-collisional", 28.0),
              ("smooth", "collisional", 15.0), ("rough", "collisional", 20.0))


def cold_steady(repeats: int, log) -> dict:
    """Issue 12: a cold `granflow steady --depth 9.89` process (empty walk table, compiled
    forms) against a bare `import dolfinx` process, on both planes and both theories; mdot*
    against a tolerance-driven solve to 1e-9 of the same state."""
    exe = Path(sys.executable).with_name("granflow")
    bare = bare_import(repeats)
    rows = []
    for plane, theory, theta in COLD_CASES:
        args = ["steady", "--depth", str(TABLE3), "--plane", plane, "--theory", theory,
                "--theta", str(theta), "--json"]
        cpus, out = [], None
        for _ in range(repeats + 1):
            with tempfile.TemporaryDirectory() as tmp:     # an empty walk table, the JIT cache
                jit = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fenics"
                if jit.is_dir():
                    (Path(tmp) / "fenics").symlink_to(jit)
                env = dict(os.environ, XDG_CACHE_HOME=tmp)
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                res = subprocess.run([str(exe), *args], capture_output=True, text=True, env=env)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
            if res.returncode != 0:
                log(f"  cold steady {plane} {theory} failed: {res.stderr.strip()[-300:]}")
                break
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            out = json.loads(res.stdout)
        if out is None:
            rows.append(dict(plane=plane, theory=theory, theta=theta, failed=True))
            continue
        error, ref_tol = math.nan, None
        for ref_tol in (1e-8, 1e-7):       # rough collisional stalls at 2.5e-8 on 6400 cells
            try:
                _, ref = solve_to_tolerance(make_parameters(plane, theory, theta=theta),
                                            "depth", TABLE3, ref_tol, near_mdot=out["mdot"])
                error = abs(out["mdot"] / ref.values["mdot"] - 1)
                break
            except NoSteadyState as err:
                log(f"  cold steady {plane} {theory}: no reference at tol {ref_tol:g} ({err})")
        row = dict(plane=plane, theory=theory, theta=theta, cpu_s=min(cpus[1:] or cpus),
                   mdot=out["mdot"], error=error, reference_tol=ref_tol)
        row["ratio"] = row["cpu_s"] / bare["cpu_s"]
        log(f"  cold steady {plane} {theory} {theta:g} deg: {row['cpu_s']:.2f} s cpu, "
            f"{row['ratio']:.2f}x the bare import, mdot* error {row['error']:.1e}")
        rows.append(row)
    return dict(bare=bare, rows=rows)


# --- 3. peer against FE along the branches ----------------------------------------------------
def compare_branch(params, fe_points, tol, min_slip, log) -> dict:
    peer = PeerBVP(params, tol=tol)
    upper = max(p["depth"] for p in fe_points) * 1.02
    br = peer.branch(upper, lower_slip=min_slip)
    slips = np.array([s.values["u_slip"] for s in br])
    keys = ("depth", "holdup", "mdot", "T_base", "u_surface", "nu_surface")
    # each FE point is matched in its better-conditioned parameter: the slip velocity where the
    # branch is steep in h/d (near the folds), the depth where it is flat in u_sl* (deep layers,
    # where d ln(h/d)/d ln(u_sl*) reaches -50 and a match in u_sl* would amplify every error)
    lnA = np.log([p["depth"] for p in fe_points])
    lnu = np.log([p["u_slip"] for p in fe_points])
    slope = np.abs(np.gradient(lnA, lnu))
    rows, skipped = [], 0
    for p, sl in zip(fe_points, slope):
        if p["u_slip"] < max(min_slip, slips.min()) or p["u_slip"] > slips.max():
            skipped += 1
            continue
        near = br[int(np.argmin(np.abs(slips - p["u_slip"])))]
        st, matched = None, "u_slip"
        if sl > 1.0:
            try:
                st, matched = peer.at_depth(near, p["depth"]), "depth"
                if abs(st.values["u_slip"] / p["u_slip"] - 1) > 1e-3:   # another state at
                    st, matched = None, "u_slip"                        # this depth (S-curve)
            except PeerError:
                st = None
        try:
            st = st or peer.at_slip(near, p["u_slip"])
        except PeerError:
            skipped += 1
            continue
        rows.append({k: (p[k], st.values[k]) for k in keys + ("u_slip",)})
        rows[-1]["matched"] = matched
    diff = {k: max(abs(r[k][1] / r[k][0] - 1) for r in rows) for k in keys + ("u_slip",)}
    worst = max(rows, key=lambda r: abs(r["mdot"][1] / r["mdot"][0] - 1))
    log(f"  {len(rows)} points compared ({skipped} outside the peer's reach), max relative "
        "differences: " + ", ".join(f"{k} {v:.1e}" for k, v in diff.items()))
    return dict(compared=len(rows), skipped=skipped, max_rel_diff=diff, rows=rows,
                worst_mdot_at=dict(depth=worst["depth"][0], u_slip=worst["u_slip"][0],
                                   matched=worst["matched"]),
                peer_stalled=peer.stalled, peer_points=len(br))


def spot_check(params, depth: float, mdot_hint: float, log) -> dict:
    """Both solvers tightened at one branch point: FE P2 800 cells against the peer at tol 1e-8
    (the crossing of h/d = depth nearest mdot_hint)."""
    fe = SteadyStates(params, Discretization(cells=800)).solve("depth", depth, near_mdot=mdot_hint).values
    peer = PeerBVP(params, tol=1e-8)
    br = peer.branch(depth * 1.05)
    best = peer.nearest_at_depth(br, depth, "mdot", mdot_hint)
    diff = abs(best.values["mdot"] / fe["mdot"] - 1)
    log(f"  spot check h/d = {depth:.4f}: FE 800 cells mdot* {fe['mdot']:.10f}, peer tol 1e-8 "
        f"{best.values['mdot']:.10f}, relative difference {diff:.1e}")
    return dict(depth=depth, fe_mdot=fe["mdot"], peer_mdot=best.values["mdot"], rel_diff=diff)


# --- 4. profiles --------------------------------------------------------------------------------
def profile_hot_path(params, disc) -> dict:
    out = {}
    chute = SteadyStates(params, disc)
    list(chute.branch(1.0, 1.5))
    prof = cProfile.Profile()
    prof.enable()
    for _ in chute.branch(1.0, 30.0):
        pass
    prof.disable()
    out["branch"] = _top(prof)
    sys_, _ = chute.system("depth")
    chute.solve("depth", TABLE3)
    X = sys_.get()
    fix_parameter(sys_, NEIGHBOUR)
    Xn = X.copy()
    Xn[-1] = NEIGHBOUR
    sys_.solve(Xn)
    Xn = sys_.get()
    Xn[-1] = TABLE3
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(50):
        fix_parameter(sys_, TABLE3)
        sys_.solve(Xn)
        chute.model.evaluate()
    prof.disable()
    out["steady_x50"] = _top(prof)
    return out


def _top(prof, n=12) -> list[tuple]:
    st = pstats.Stats(prof)
    total = st.total_tt
    rows = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:n]
    out = []
    for (fname, line, func), (cc, nc, tt, ct, _) in rows:
        short = f"{Path(fname).name}:{line}({func})" if line else func
        out.append((short, nc, tt, 100 * tt / total))
    return [("total", 0, total, 100.0)] + out


# --- 5. transient hook ----------------------------------------------------------------------------
def transient_section(quick: bool, log=print) -> dict | None:
    """Transient work-precision with granflow_fem.timestep / granflow_fem.dynamics (issue 4's
    integrator; its API: Transient(model).rest(H), .run(scheme, t_final, until_steady, policy=
    StepPolicy(rtol, atol)), .observe()).

    Closed chute at the Table 3 hold-up, from rest, FE P2 100 cells: (a) error of mdot* and of the
    velocity profile at a fixed time t~ = T_FIXED against a tight BDF2 run (rtol = atol = 1e-8),
    against wall time, per scheme and tolerance; (b) time to reach steady state (RMS rate below
    1e-9) and the steady mdot* against the steady solver.  Returns None without the module.
    """
    try:
        from granflow_fem.chute.transient import Transient
        from granflow_fem.discretize.model import ChuteModel
        from granflow_fem.solvers.timestep import StepPolicy
    except ImportError:
        return None
    T_FIXED = 100.0
    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    disc = Discretization(cells=100)
    chute = SteadyStates(params, disc)
    steady = chute.solve("depth", TABLE3).values
    H = steady["holdup"]
    model = ChuteModel(params, disc)
    flow = Transient(model)

    def run(scheme, tol, t_final, until_steady):
        flow.rest(H)
        t0 = time.perf_counter()
        res = flow.run(scheme, t_final=t_final, until_steady=until_steady,
                       policy=StepPolicy(rtol=tol, atol=tol))
        wall = time.perf_counter() - t0
        u = model.w.x.array[model.dofs["u"]].copy()
        return res, wall, flow.observe(), u

    run("bdf2", 1e-3, 1.0, False)                      # JIT
    _, _, ref_obs, ref_u = run("bdf2", 1e-8, T_FIXED, False)
    schemes = ("be", "bdf2") if quick else ("be", "bdf2", "ts-bdf", "ts-arkimex")
    tols = (1e-4,) if quick else (1e-3, 1e-4, 1e-5)
    fixed, to_steady = [], []
    for scheme in schemes:
        for tol in tols:
            try:
                res, wall, obs, u = run(scheme, tol, T_FIXED, False)
                row = dict(scheme=scheme, tol=tol, wall_s=wall, steps=res.steps,
                           rejected=res.rejected_steps, t_end=res.t_final,
                           mdot_err=abs(obs["mdot"] / ref_obs["mdot"] - 1),
                           u_err=float(np.max(np.abs(u - ref_u)) / np.max(np.abs(ref_u))))
            except Exception as err:      # a failing scheme is reported, not fatal
                row = dict(scheme=scheme, tol=tol, failed=str(err))
            fixed.append(row)
            log(f"  transient {scheme} tol {tol:.0e} to t~ = {T_FIXED:g}: " + (
                row.get("failed") or f"{row['wall_s']:.2f} s, {row['steps']} steps, mdot err "
                                     f"{row['mdot_err']:.1e}, u err {row['u_err']:.1e}"))
        try:
            res, wall, obs, _ = run(scheme, 1e-4, math.inf, True)
            row = dict(scheme=scheme, tol=1e-4, wall_s=wall, steps=res.steps,
                       rejected=res.rejected_steps, t_end=res.t_final, steady=res.steady,
                       mdot_vs_steady=abs(obs["mdot"] / steady["mdot"] - 1),
                       mass_error=obs["mass_error"])
        except Exception as err:
            row = dict(scheme=scheme, tol=1e-4, failed=str(err))
        to_steady.append(row)
    L = [f"Closed chute at the Table 3 hold-up H = {H:.6f}, from rest (FE P2 100 cells). "
         f"(a) state at t~ = {T_FIXED:g} against BDF2 at rtol = atol = 1e-8 (one run each):\n",
         "| scheme | tol | wall [s] | steps (rejected) | t~ reached | mdot* error | u~ error |",
         "|---|---|---|---|---|---|---|"]
    for r in fixed:
        if "failed" in r:
            L.append(f"| {r['scheme']} | {r['tol']:.0e} | failed: {r['failed']} | | | | |")
        else:
            L.append(f"| {r['scheme']} | {r['tol']:.0e} | {r['wall_s']:.2f} | {r['steps']} "
                     f"({r['rejected']}) | {r['t_end']:.6g} | {r['mdot_err']:.1e} | "
                     f"{r['u_err']:.1e} |")
    L += ["\n(b) from rest until steady (RMS rate < 1e-9), rtol = atol = 1e-4:\n",
          "| scheme | wall [s] | steps (rejected) | t~ | steady | mdot* vs steady solve | "
          "mass drift |", "|---|---|---|---|---|---|---|"]
    for r in to_steady:
        if "failed" in r:
            L.append(f"| {r['scheme']} | failed: {r['failed']} | | | | | |")
        else:
            L.append(f"| {r['scheme']} | {r['wall_s']:.2f} | {r['steps']} ({r['rejected']}) | "
                     f"{r['t_end']:.4g} | {r['steady']} | {r['mdot_vs_steady']:.1e} | "
                     f"{r['mass_error']:.1e} |")
    return dict(fixed=fixed, to_steady=to_steady, markdown="\n".join(L) + "\n")


# --- plots and report ----------------------------------------------------------------------------
def plot_work_precision(R: dict, path: Path) -> None:
    """Steady work-precision at Table 3 (two panels) and the Fig 7a deliverable (third panel):
    time against the error from the exact model."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    for ax, key, label in ((axes[0], "mdot_err", r"relative error in $\dot m^*$ vs exact"),
                           (axes[1], "profile_err", r"profile error vs exact (max of $\nu$, $u^*$, $T^*$)")):
        for law in ("inverse", "regularized"):
            for deg, marker in ((1, "s"), (2, "o")):
                for grading, ls in ((0.0, ":"), (4.0, "-"), (8.0, "--")):
                    rows = [r for r in R["steady_fe"] if r["degree"] == deg and
                            r["grading"] == grading and r.get("friction") == law
                            and "failed" not in r]
                    if not rows:
                        continue
                    rows.sort(key=lambda r: r["cells"])
                    ax.loglog([max(r[key], 1e-13) for r in rows],
                              [1e3 * r["warm_cpu_s"] for r in rows], marker=marker, ls=ls,
                              color=None if law == "inverse" else "grey",
                              label=f"FE P{deg}, grading {grading:g}, {law}")
        pr = sorted(R["steady_peer"], key=lambda r: -r["tol"])
        ax.loglog([max(r[key], 1e-13) for r in pr], [1e3 * r["warm_cpu_s"] for r in pr], "k^-",
                  label="collocation peer, exact locking")
        ax.axvline(1e-6, color="grey", lw=0.8)
        ax.set_xlabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("time of a warm steady solve [ms]\n(process CPU time, min of repeats)")
    axes[0].legend(fontsize=6)
    ax = axes[2]
    b = R["branch"]
    for r in b["rows"]:
        err = max(r.get("fold_err", math.nan), r.get("extremum_err", math.nan))
        style = {"FE": "o" if r["friction"] == "inverse" else "s", "peer": "^"}[r["solver"]]
        ax.loglog([err], [r["cpu_s"]], style, label=f"{r['solver']} {r['friction']}: "
                                                     f"{r['setting']} (in-process)")
    for c in b.get("cli", []):
        if "failed" not in c:
            ax.loglog([max(c["fold_err"], c["extremum_err"])], [c["cpu_s"]], "*", ms=12,
                      label=f"granflow branch {c['setting']} (process)")
    auto = R.get("auto", {})
    if "sweep" in auto:
        sw = auto["sweep"][:-1]          # the finest NTST is the folds' reference
        ax.loglog([max(r["fold_err"], r["extremum_err"]) for r in sw], [r["cpu_s"] for r in sw],
                  "kD-", label="AUTO-07p, NTST " + ", ".join(str(r["ntst"]) for r in sw))
        for r in sw:
            ax.annotate(str(r["ntst"]), (max(r["fold_err"], r["extremum_err"]), r["cpu_s"]),
                        fontsize=7, xytext=(4, 2), textcoords="offset points")
    ax.axvline(1e-6, color="grey", lw=0.8)
    ax.set_xlabel("max of fold and mdot* extremum errors vs exact")
    ax.set_ylabel("Fig 7a deliverable, h/d 1 -> 30 [s CPU]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.suptitle("Work-precision against the exact (eps -> 0) model: Table 3 steady solves "
                 "(left, middle) and the Fig 7a branch with folds and extrema (right)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_branches(cmp6, cmp7, cmp6f, cmp7f, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex="col",
                             gridspec_kw={"height_ratios": [2, 1]})
    for col, (name, cmp, fine) in enumerate((("Fig 6a, collisional", cmp6, cmp6f),
                                             ("Fig 7a, frictional-collisional", cmp7, cmp7f))):
        rows = cmp["rows"]
        A = np.array([r["depth"][0] for r in rows])
        ax = axes[0, col]
        ax.plot(A, [r["mdot"][0] for r in rows], "-", lw=1.2, label="FE (P2, 200 cells)")
        ax.plot([r["depth"][1] for r in rows], [r["mdot"][1] for r in rows], "k.", ms=3,
                label="peer (solve_bvp)")
        ax.set_ylabel(r"$\dot m^*$")
        ax.set_title(name, fontsize=10)
        ax.legend(fontsize=8)
        ax = axes[1, col]
        for c, mesh, marker in ((cmp, "FE 200 cells", "."), (fine, "FE 400 cells", "x")):
            Ac = [r["depth"][0] for r in c["rows"]]
            for key, color in (("mdot", "tab:blue"), ("T_base", "tab:orange")):
                ax.semilogy(Ac, [max(abs(r[key][1] / r[key][0] - 1), 1e-16) for r in c["rows"]],
                            marker, color=color, ms=3, label=f"{key}, {mesh}")
        ax.set_xlabel("h/d (FE)")
        ax.set_ylabel("|peer/FE - 1|")
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def fmt(x, spec=".2e"):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def write_report(R: dict, path: Path) -> None:
    L = []
    w = L.append
    w("# Work-precision benchmarks (generated by `make bench`; do not edit by hand)\n")
    w(f"Generated {R['date']} on {R['machine']}, {R['cpus']} cores shared; 1-min load average "
      f"{R['load_start']:.2f} at the start, {R['load_end']:.2f} at the end"
      f"{' (QUICK run: fewer configurations)' if R['quick'] else ''}. "
      f"Total run time {R['runtime_s']:.0f} s. Times are minima of repeated runs after a warm-up "
      "(the first call compiles the forms), given as process CPU time / wall time: on this "
      "shared machine the CPU time is the better estimate of the wall time on an idle core "
      "(all solvers are single-threaded), and the targets are judged on it.\n")
    t = R["targets"]
    w("## Targets of issue 5\n")
    w("| target | measured | met |\n|---|---|---|")
    for row in t:
        w(f"| {row['target']} | {row['measured']} | {'yes' if row['met'] else '**no**'} |")
    w("")
    ex = R["exact"]
    w("## The exact model (eps -> 0) and how errors are split\n")
    w("Every error below is relative and against the exact model: Coulomb friction with exact "
      "locking (A2 in its max(0, .) form), no regularization, mesh -> 0. Table 3 (h/d = 9.89): "
      f"the collocation peer with exact locking (solve_bvp, tol 1e-6, {ex['table3_nodes']} "
      "nodes; residual control refines around the locking corner). Folds and extrema of Fig 7a: "
      f"{ex['branch']['source']}. Each error is split into its discretization part (against "
      "the same friction law and eps on a 4x finer mesh) and its regularization part (that "
      "finer mesh against the exact model). In brackets after granflow's CLI values: their "
      "relative error. (demos/regularization.py's eps -> 0 extrapolation of the regularized "
      "law gives mdot* = 4.119982.)\n")
    w("| Table 3 | mdot* | u_L* | u_sl* | T0* |\n|---|---|---|---|---|")
    w("| exact | " + " | ".join(f"{ex['table3'][k]:.10f}" for k in TABLE3_KEYS) + " |")
    auto = R.get("auto", {})
    if "sweep" in auto:
        fin = auto["sweep"][-1]
        w(f"| AUTO-07p NTST {fin['ntst']} | " + " | ".join(
            f"{fin['table3'][k]:.10f}" for k in TABLE3_KEYS) + " |")
        a = auto.get("timed")
        w(f"| AUTO-07p NTST {a['ntst']} (the timed deliverable) | " + " | ".join(
            f"{a['table3'][k]:.10f}" for k in TABLE3_KEYS) + " |")
    for law, r in R.get("cli_steady", {}).items():
        if "failed" not in r:
            w(f"| `granflow steady --depth 9.89 --friction {law}` (defaults) | " + " | ".join(
                f"{r[k]:.10f} ({abs(r[k] / ex['table3'][k] - 1):.1e})" for k in TABLE3_KEYS)
              + " |")
    for law, r in R["reference"].items():
        w(f"| FE P2 {r['cells']} cells, {law} law, eps {r['eps']:g} | " + " | ".join(
            f"{r['values'][k]:.10f}" for k in TABLE3_KEYS) + " |")
    for law, r in R["reference"].items():
        w(f"| regularization error of the {law} law at eps {r['eps']:g} | " + " | ".join(
            f"{r['regularization_err'][k]:.1e}" for k in TABLE3_KEYS) + " |")
    b_ = ex["branch"]
    w(f"\nFig 7a, exact: folds at h/d = {b_['fold_upper']:.8f}, {b_['fold_lower']:.8f}; mdot* "
      f"max {b_['mdot_max']:.8f}, min {b_['mdot_min']:.8f}.\n")
    w("## 1. Steady solve at Table 3 (h/d = 9.89)\n")
    w("Errors: mdot* relative; profile = max over nu, u*, T* of the max-norm difference on "
      f"{XI_SAMPLES.size} points of the mass coordinate, relative to the exact profile's max; "
      "total = against the exact model, disc. = against the same law on P2 "
      f"{next(iter(R['reference'].values()))['cells']} cells. "
      f"warm: Newton from the converged state at h/d = {NEIGHBOUR} (a nearby earlier solve) + "
      f"evaluate(); from h/d = {FAR_NEIGHBOUR}: the same from one step of the package's branch "
      "trace there; locked: from the explicit locked-flow solution (analytic.locked_flow); "
      "cold: SteadyStates.solve from a thin layer.\n")
    w(f"| law | solver | cells | grading | unknowns | mdot* error (disc.) | profile error (disc.) "
      f"| warm cpu/wall [ms] (its) | from h/d = {FAR_NEIGHBOUR} cpu/wall [ms] (its) | from "
      "locked flow cpu/wall [ms] (its) | cold cpu/wall [s] |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in R["steady_fe"]:
        if "failed" in r:
            w(f"| {r['friction']} | {r['solver']} | {r['cells']} | {r['grading']:g} | - | "
              f"failed: {r['failed']} | | | | | |")
            continue
        locked = (f"{1e3 * r['locked_cpu_s']:.2f} / {1e3 * r['locked_s']:.2f} "
                  f"({r['locked_its']})" if "locked_s" in r else "no convergence")
        cold = (f"{r['cold_cpu_s']:.2f} / {r['cold_s']:.2f}" if "cold_s" in r else "-")
        w(f"| {r['friction']} | {r['solver']} | {r['cells']} | {r['grading']:g} | "
          f"{r['unknowns']} | {fmt(r['mdot_err'])} ({fmt(r['mdot_err_disc'])}) | "
          f"{fmt(r['profile_err'])} ({fmt(r['profile_err_disc'])}) | "
          f"{1e3 * r['warm_cpu_s']:.2f} / {1e3 * r['warm_s']:.2f} ({r['warm_its']}) | "
          f"{1e3 * r['far_cpu_s']:.2f} / {1e3 * r['far_s']:.2f} ({r['far_its']}) | {locked} | "
          f"{cold} |")
    w("\nThe collocation peer with exact locking (its discretization error only):\n")
    w("| peer tol | nodes | mdot* error | profile error | warm cpu/wall [ms] | cold cpu/wall [s] "
      "(branch points) |")
    w("|---|---|---|---|---|---|")
    for r in R["steady_peer"]:
        w(f"| {r['tol']:.0e} | {r['nodes']} | {fmt(r['mdot_err'])} | {fmt(r['profile_err'])} | "
          f"{1e3 * r['warm_cpu_s']:.1f} / {1e3 * r['warm_s']:.1f} | {r['cold_cpu_s']:.2f} / "
          f"{r['cold_s']:.2f} ({r['branch_points']}) |")
    w("\n![work-precision](work_precision.png)\n")
    w("## 2. Whole Fig 7a branch, h/d = 1 to 30, folds and mdot* extrema\n")
    b = R["branch"]
    w("Errors against the exact folds and extrema; in brackets the discretization part "
      "(against the same law on P2 400 cells). The regularization part, P2 400 cells against "
      "exact: " + "; ".join(f"{law}: folds {fmt(e.get('fold_err'), '.1e')}, extrema "
                           f"{fmt(e.get('extremum_err'), '.1e')}"
                           for law, e in b["reference"].items()) + ".\n")
    w("| solver | law | setting | cpu / wall [s] | points | fold error (disc.) | extremum (mdot*) "
      "error (disc.) | end |")
    w("|---|---|---|---|---|---|---|---|")
    for r in b["rows"]:
        disc = lambda k: f" ({fmt(r[k])})" if k in r else ""          # noqa: E731
        w(f"| {r['solver']} | {r['friction']} | {r['setting']} | {r['cpu_s']:.2f} / "
          f"{r['time_s']:.2f} | {r['points']} | {fmt(r.get('fold_err'))}{disc('fold_err_disc')} "
          f"| {fmt(r.get('extremum_err'))}{disc('extremum_err_disc')} | {r.get('stop', '')} |")
    w("")
    w("### granflow and AUTO-07p side by side (one run, same machine)\n")
    if "load_side_by_side" in R:
        w(f"1-min load average when this part started: {R['load_side_by_side']:.2f} "
          f"({R['cpus']} cores)"
          + (f"; rerun alone on {R['fig7a_rerun']} (`--fig7a`)" if "fig7a_rerun" in R else "")
          + ".\n")
    if "skipped" in auto:
        w(f"AUTO-07p part skipped: {auto['skipped']}\n")
    else:
        a = auto["timed"]
        w("AUTO-07p: benchmarks/auto07p (granflow.f90, our own model of A1-A6 with exact "
          "locking; run.py drives the Debian auto-07p build). Its deliverable is two runs from "
          "a thin layer: h/d as principal parameter (folds = limit points, Table 3 = user "
          "point, stop at h/d = 30), then mdot* as principal parameter (its limit points are "
          "the mdot* extrema). granflow: the CLI as a new process (imports, JIT cache hits, "
          "CSV and checkpoint writes included), min of repeats after one untimed run; the "
          "in-process solve of the same defaults is in the table above. CPU time of the "
          "processes; both single-threaded (OMP_NUM_THREADS=1 for AUTO).\n")
        w("| solver | setting | cpu / wall [s] | points | fold error | extremum error | "
          "Table 3 mdot* error |\n|---|---|---|---|---|---|---|")
        bare = b["bare_import"]
        w(f"| python | `-c \"import dolfinx_solver, dolfinx\"` (the floor of every granflow "
          f"process) | {bare['cpu_s']:.2f} / {bare['wall_s']:.2f} | | | | |")
        for c in b["cli"]:
            if "failed" in c:
                w(f"| granflow | branch {c['setting']} | failed: {c['failed']} | | | | |")
                continue
            w(f"| granflow | `branch --from 1 --to 30 {c['setting']}` ({c['cells']} cells) | "
              f"{c['cpu_s']:.2f} / {c['wall_s']:.2f} | {c['points']} | "
              f"{fmt(c.get('fold_err'), '.1e')} | {fmt(c.get('extremum_err'), '.1e')} | - |")
        w(f"| AUTO-07p | NTST {a['ntst']}, NCOL 4 (min of repeats) | {a['cpu_s']:.2f} / "
          f"{a['wall_s']:.2f} | {a['points']} + {a['points_mdot_run']} | {a['fold_err']:.1e} | "
          f"{a['extremum_err']:.1e} | {a['error']['table3_mdot']:.1e} |")
        cheapest = min((r for r in auto["sweep"][:-1]
                        if max(r["fold_err"], r["extremum_err"]) <= 1e-6),
                       key=lambda r: r["cpu_s"], default=None)
        w("\nRatios granflow / AUTO-07p (issue 12's goal: <= 0.5), as processes and, in "
          "brackets, granflow's in-process solve of the same setting (table above) against the "
          "AUTO process; the process ratio cannot fall below the bare import / AUTO = "
          f"{bare['cpu_s'] / a['cpu_s']:.2f}:\n")
        for c in b["cli"]:
            if "failed" in c:
                continue
            inproc = inprocess_row(b["rows"], c)
            line = (f"- `{c['setting']}` vs NTST {a['ntst']}: **{c['cpu_s'] / a['cpu_s']:.2f}**"
                    + (f" ({inproc['cpu_s'] / a['cpu_s']:.2f})" if inproc else ""))
            if cheapest is not None:
                line += (f"; vs AUTO's cheapest setting within 1e-6, NTST {cheapest['ntst']} "
                         f"({cheapest['cpu_s']:.2f} s, one run): "
                         f"{c['cpu_s'] / cheapest['cpu_s']:.2f}"
                         + (f" ({inproc['cpu_s'] / cheapest['cpu_s']:.2f})" if inproc else ""))
            w(line)
        w("\n`granflow branch --from 1 --to 30 --tol REL` (the mesh chosen and checked by the "
          "solver, docs/cli.md; one run each): the estimate covers mdot* at the ends too, and "
          "the deep end (h/d 30, the yield surface of the locked plug inside the cells) is what "
          "needs the cells.\n")
        w("| --tol | cells | cpu / wall [s] | points | error_estimate | fold error | "
          "extremum error |\n|---|---|---|---|---|---|---|")
        for c in b.get("tol", []):
            if "failed" in c:
                w(f"| {c['setting']} | failed: {c['failed']} | | | | | |")
                continue
            w(f"| {c['setting'].split()[-1]} | {c['cells']} | "
              f"{c['cpu_s']:.2f} / {c['wall_s']:.2f} | "
              f"{c['points']} | {fmt(c.get('error_estimate'), '.1e')} | "
              f"{fmt(c.get('fold_err'), '.1e')} | {fmt(c.get('extremum_err'), '.1e')} |")
        cold = R.get("cold_steady")
        if cold:
            w(f"\nA cold `granflow steady --depth {TABLE3} --plane P --theory T --theta A` "
              "process (an empty walk table, the compiled forms of the JIT cache; min of repeats "
              "after one untimed run) against the bare `import dolfinx` process "
              f"({cold['bare']['cpu_s']:.2f} s cpu); mdot* against a `--tol` solve (1e-8, else "
              "1e-7) of the same state (issue 12's goal: at most 2x, mdot* within 1e-6):\n")
            w("| plane | theory | theta | cpu [s] | / bare import | mdot* | error |\n"
              "|---|---|---|---|---|---|---|")
            for c in cold["rows"]:
                if c.get("failed"):
                    w(f"| {c['plane']} | {c['theory']} | {c['theta']:g} | failed | | | |")
                    continue
                w(f"| {c['plane']} | {c['theory']} | {c['theta']:g} | {c['cpu_s']:.2f} | "
                  f"{c['ratio']:.2f} | {c['mdot']:.8f} | {c['error']:.1e} (tol "
                  f"{c.get('reference_tol') or 1e-8:g}) |")
        w("\nAUTO-07p's NTST sweep (NCOL 4, one run each; folds and extrema against "
          f"{auto['reference_is']}, Table 3 against the exact peer):\n")
        w("| NTST | cpu / wall [s] | points (run 1 + run 2) | upper fold h/d | lower fold h/d | "
          "mdot* max | mdot* min | Table 3 mdot* | fold error | extremum error | Table 3 mdot* "
          "error |\n|---|---|---|---|---|---|---|---|---|---|---|")
        for r in auto["sweep"]:
            v = r["values"]
            w(f"| {r['ntst']} | {r['cpu_s']:.2f} / {r['wall_s']:.2f} | {r['points']} + "
              f"{r['points_mdot_run']} | {v['fold_upper']:.8f} | {v['fold_lower']:.8f} | "
              f"{v['mdot_max']:.8f} | {v['mdot_min']:.8f} | {v['table3_mdot']:.8f} | "
              f"{r['fold_err']:.1e} | {r['extremum_err']:.1e} | {r['error']['table3_mdot']:.1e} |")
        w("\nAUTO's values do not converge like a power of NTST at Table 3: the velocity profile "
          "has a corner where the layer locks (u* is C1), and the collocation error depends on "
          "where that corner falls in its mesh interval. The folds and extrema converge "
          "monotonically from NTST 50 on.\n")
    w("![work-precision](work_precision.png)\n")
    w("## 3. Peer against FE, point by point along the branches\n")
    w("Both solvers on the same regularized model here (Fig 7a: the regularized law at eps "
      "1e-4 in both; Fig 6a has no friction), so the differences are those of two "
      "discretizations. "
      "Every FE branch point (package step policy) is matched by a peer solve (tol 1e-6) in its "
      "better-conditioned parameter: the slip velocity u_sl* where the branch is steep in h/d "
      "(|d ln(h/d)/d ln u_sl*| <= 1, around the folds), the depth elsewhere (deep layers, where "
      "h/d changes 50x faster than u_sl*). Maximum relative differences over the branch:\n")
    w("| branch | FE mesh | points compared | outside peer's reach | depth | holdup | mdot* | T0* "
      "| u_sl* | u_L* | nu_s | largest mdot* difference at |\n"
      "|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, key, mesh in (("Fig 6a collisional", "fig6a", "P2 200"),
                            ("Fig 6a collisional", "fig6a_400", "P2 400"),
                            ("Fig 7a frictional-collisional", "fig7a", "P2 200"),
                            ("Fig 7a frictional-collisional", "fig7a_400", "P2 400")):
        c = R["compare"][key]
        d = c["max_rel_diff"]
        w(f"| {name} | {mesh} | {c['compared']} | {c['skipped']} | {d['depth']:.1e} | "
          f"{d['holdup']:.1e} | {d['mdot']:.1e} | {d['T_base']:.1e} | {d['u_slip']:.1e} | "
          f"{d['u_surface']:.1e} | {d['nu_surface']:.1e} | h/d = {c['worst_mdot_at']['depth']:.3f} "
          f"(matched in {c['worst_mdot_at']['matched']}) |")
    w("\nWhere the 200- and 400-cell FE branches differ from the peer differently, the difference "
      "is FE mesh error (deep layers on Fig 7a: the default mesh, graded in the mass coordinate, "
      "resolves the basal shear layer less well as h/d grows); where they give the same "
      "difference it is the peer's own error at tol 1e-6. Spot checks with both solvers "
      "tightened (FE P2 800 cells, peer tol 1e-8) at the largest differences:\n")
    for c in R["compare"].get("spot", []):
        w(f"- {c['name']}, h/d = {c['depth']:.4f}: FE {c['fe_mdot']:.10f}, peer "
          f"{c['peer_mdot']:.10f}, relative difference {c['rel_diff']:.1e}")
    for key in ("fig6a", "fig7a"):
        if R["compare"][key].get("peer_stalled"):
            w(f"\n{key}: {R['compare'][key]['peer_stalled']}")
    w("\n![branches](branches.png)\n")
    w("## 4. Hot path (cProfile, FE P2 200 cells)\n")
    for name, rows in R["profile"].items():
        w(f"**{name}** (total {rows[0][2]:.2f} s)\n")
        w("| function | calls | own time [s] | share |\n|---|---|---|---|")
        for fn, nc, tt, share in rows[1:]:
            w(f"| `{fn}` | {nc} | {tt:.3f} | {share:.0f} % |")
        w("")
    w("## 5. Transient\n")
    if R.get("transient"):
        w(R["transient"]["markdown"])
    else:
        w("Hook: `transient_section()` in benchmarks/work_precision.py (time-stepping "
          "work-precision for BE, BDF2 and the PETSc TS schemes) is not filled in yet.\n")
    path.write_text("\n".join(L) + "\n")


# --- main -----------------------------------------------------------------------------------------
def fe_branch_rows(fc, fc_reg, ref_events: list[dict], quick: bool, log):
    """The in-process FE branches of Fig 7a (both laws; the package defaults and settings
    chosen for 1e-6): their rows, the errors of the P2 400-cell references against the exact
    events, and the points of the regularized law's default and reference branches."""
    rows = []
    fe_refs = {}
    for prm in (fc, fc_reg):
        _, res = fe_branch(prm, Discretization(cells=400))
        fe_refs[prm.friction] = res
    reference = {law: fold_errors(r["events"], ref_events) for law, r in fe_refs.items()}
    fe7_fine = fe_refs[fc_reg.friction]["points"]
    branch_cfgs = [(fc, "package defaults (P2 200 cells)", Discretization(), None, None),
                   (fc, "P2 100 cells", Discretization(cells=100), None, None),
                   (fc, "P2 75 cells", Discretization(cells=75), None, None),
                   (fc, f"P{DELIVERABLE[0]} {DELIVERABLE[1]} cells",
                    Discretization(cells=DELIVERABLE[1], degree=DELIVERABLE[0]), None, None),
                   (fc_reg, "package defaults (P2 200 cells)", Discretization(), None, None)]
    if quick:
        branch_cfgs = branch_cfgs[::3]
    for prm, setting, disc, ds_max, rtol in branch_cfgs:
        t, res = fe_branch(prm, disc, ds_max, rtol, runs=1 if quick else 2)
        disc_err = fold_errors(res["events"], fe_refs[prm.friction]["events"])
        row = dict(solver="FE", friction=prm.friction, eps=prm.eps, setting=setting,
                   time_s=t[0], cpu_s=t[1], points=len(res["points"]), stop=res["stop"],
                   fold_err_disc=disc_err.get("fold_err"),
                   extremum_err_disc=disc_err.get("extremum_err"),
                   **fold_errors(res["events"], ref_events))
        log(f"  FE {prm.friction} {setting}: {t[0]:.2f} s (cpu {t[1]:.2f}), {row['points']} "
            f"points, fold err {fmt(row.get('fold_err'))}, extremum err "
            f"{fmt(row.get('extremum_err'))}")
        rows.append(row)
        if prm is fc_reg and setting.startswith("package"):
            fe7_points = res["points"]
    return rows, reference, fe7_points, fe7_fine


def targets_of(R: dict, rows: list[dict]) -> list[dict]:
    """The target rows of REPORT.md from the results ``R`` and the branch rows ``rows``."""
    fe_ok = [r for r in R["steady_fe"] if "failed" not in r and r["mdot_err"] <= 1e-6
             and r["warm_mdot_err"] <= 1e-6]
    best_fe = min(fe_ok, key=lambda r: r["warm_cpu_s"]) if fe_ok else None
    peer_ok = [r for r in R["steady_peer"] if r["mdot_err"] <= 1e-6]
    best_peer = min(peer_ok, key=lambda r: r["warm_cpu_s"]) if peer_ok else None
    fe_br = [r for r in rows if r["solver"] == "FE" and r.get("fold_err", 1) <= 1e-6]
    pe_br = [r for r in rows if r["solver"] == "peer" and r.get("fold_err", 1) <= 1e-6]
    best_fb = min(fe_br, key=lambda r: r["cpu_s"]) if fe_br else None
    best_pb = min(pe_br, key=lambda r: r["cpu_s"]) if pe_br else None
    targets = []
    if best_fe:
        targets.append(dict(
            target="steady solve at Table 3, mdot* error <= 1e-6, < 10 ms (warm)",
            measured=f"{1e3 * best_fe['warm_cpu_s']:.2f} ms cpu, {1e3 * best_fe['warm_s']:.2f} wall ({best_fe['solver']}, {best_fe['cells']} "
                     f"cells, grading {best_fe['grading']:g}; error {best_fe['mdot_err']:.1e})",
            met=best_fe["warm_cpu_s"] < 0.010))
        cold = [r for r in fe_ok if "cold_s" in r]
        if cold:
            c = min(cold, key=lambda r: r["cold_cpu_s"])
            targets.append(dict(
                target="(same, cold start from a thin layer, SteadyStates.solve)",
                measured=f"{c['cold_cpu_s']:.2f} s cpu, {c['cold_s']:.2f} wall ({c['solver']}, {c['cells']} cells)",
                met=c["cold_cpu_s"] < 0.010))
    if best_fb:
        targets.append(dict(target="Fig 7a branch 1..30 with folds to 1e-6, < 1 s",
                            measured=f"{best_fb['cpu_s']:.2f} s cpu, {best_fb['time_s']:.2f} wall ({best_fb['setting']}; fold "
                                     f"error {best_fb['fold_err']:.1e})",
                            met=best_fb["cpu_s"] < 1.0))
    if best_fe and best_peer:
        ratio = best_peer["warm_cpu_s"] / best_fe["warm_cpu_s"]
        targets.append(dict(target=">= 10x faster than the peer at equal accuracy (steady, "
                                   "mdot* error <= 1e-6, warm)",
                            measured=f"{ratio:.1f}x (peer tol {best_peer['tol']:.0e}: "
                                     f"{1e3 * best_peer['warm_cpu_s']:.1f} ms cpu)", met=ratio >= 10))
    if best_fb and best_pb:
        ratio = best_pb["cpu_s"] / best_fb["cpu_s"]
        targets.append(dict(target=">= 10x faster than the peer at equal accuracy (branch, "
                                   "folds <= 1e-6)",
                            measured=f"{ratio:.1f}x (peer {best_pb['setting']}: "
                                     f"{best_pb['cpu_s']:.1f} s cpu)", met=ratio >= 10))
    targets += fig7a_targets(R, rows)
    return targets


def fig7a_targets(R: dict, rows: list[dict]) -> list[dict]:
    """The target rows of the Fig 7a deliverable: each `granflow branch` process of
    R["branch"]["cli"] against AUTO-07p's timed run (``rows``: the in-process FE rows)."""
    targets = []
    a = R["auto"].get("timed")
    for c in R["branch"]["cli"]:
        if a is None or "failed" in c:
            continue
        ok = max(c.get("fold_err", 1), c.get("extremum_err", 1)) <= 1e-6
        ratio = c["cpu_s"] / a["cpu_s"]
        inproc = inprocess_row(rows, c)
        targets.append(dict(
            target=f"issue 12: Fig 7a deliverable (folds and mdot* extrema within 1e-6 of the "
                   f"exact model), `granflow branch --from 1 --to 30 {c['setting']}` "
                   f"/ AUTO-07p (NTST {a['ntst']}, NCOL 4) <= 0.5",
            measured=f"{ratio:.2f} (process: granflow {c['cpu_s']:.2f} s cpu / {c['wall_s']:.2f} "
                     f"wall, {c['points']} points, fold err {fmt(c.get('fold_err'), '.1e')}, "
                     f"extremum err {fmt(c.get('extremum_err'), '.1e')}; AUTO {a['cpu_s']:.2f} s "
                     f"cpu / {a['wall_s']:.2f} wall, {a['points']} + {a['points_mdot_run']} points, "
                     f"fold err {a['fold_err']:.1e}, extremum err {a['extremum_err']:.1e}); "
                     + (f"in-process solve only: {inproc['cpu_s'] / a['cpu_s']:.2f}"
                        if inproc else ""),
            met=ok and ratio <= 0.5))
    return targets


def fig7a_only(out: Path, log) -> None:
    """Rerun only the Fig 7a processes side by side (AUTO-07p's timed run, the bare import,
    the `granflow branch` processes) into OUT/results.json and rewrite REPORT.md: a check of
    the deliverable's ratio in a minute instead of the whole benchmark."""
    R = json.loads((out / "results.json").read_text())
    fc = make_parameters("smooth", "frictional-collisional", theta=15.0)
    ref_events = exact_events(R["exact"]["branch"])
    R["load_side_by_side"] = load()
    if "timed" in R["auto"]:
        work = Path(tempfile.mkdtemp(prefix="granflow-auto07p-"))
        timed = [auto07p.fig7a(fc, auto07p.Settings(ntst=AUTO_TIMED_NTST), work)
                 for _ in range(3)]
        shutil.rmtree(work, ignore_errors=True)
        R["auto"]["timed"].update(cpu_s=min(r["cpu_s"] for r in timed),
                                  wall_s=min(r["wall_s"] for r in timed))
        log(f"  AUTO NTST {AUTO_TIMED_NTST}: {R['auto']['timed']['cpu_s']:.2f} s cpu")
    b = R["branch"]
    fc_reg = make_parameters("smooth", "frictional-collisional", theta=15.0,
                             friction="regularized")
    fe_rows, b["reference"], _, _ = fe_branch_rows(fc, fc_reg, ref_events, False, log)
    b["rows"] = fe_rows + [r for r in b["rows"] if r["solver"] != "FE"]
    b["bare_import"] = bare_import(2)
    b["cli"] = [granflow_cli_branch(law, ref_events, 2, log) for law in ("inverse", "regularized")]
    b["cli"].append(granflow_cli_branch("inverse", ref_events, 2, log,
                                        ("--degree", str(DELIVERABLE[0]),
                                         "--cells", str(DELIVERABLE[1]))))
    R["targets"] = targets_of(R, b["rows"])
    R["fig7a_rerun"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    (out / "results.json").write_text(json.dumps(R, indent=1, default=float))
    fresh = out / "REPORT.fig7a.md"
    write_report(R, fresh)
    report = out / "REPORT.md"
    report.write_text(splice_fig7a(report.read_text(), fresh.read_text()))
    fresh.unlink()


# the parts of REPORT.md that --fig7a rewrites: (first line, the line after the part)
FIG7A_PARTS = (("| target | measured | met |", "\n\n"),
               ("## 2. Whole Fig 7a branch", "`granflow branch --from 1 --to 30 --tol"))


def splice_fig7a(old: str, new: str) -> str:
    """``old`` (REPORT.md, with the sections other scripts add) with its targets table and its
    Fig 7a branch section taken from ``new`` (write_report of the rerun)."""
    for first, after in FIG7A_PARTS:
        a, c = old.index(first), new.index(first)
        old = old[:a] + new[c:new.index(after, c)] + old[old.index(after, a):]
    return old


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer configurations (smoke run)")
    ap.add_argument("--out", default=str(HERE), help="directory of REPORT.md and the plots")
    ap.add_argument("--from-json", action="store_true",
                    help="only rewrite REPORT.md and the plots from OUT/results.json")
    ap.add_argument("--fig7a", action="store_true", help="only rerun the Fig 7a processes "
                    "side by side with AUTO-07p (into OUT/results.json) and rewrite REPORT.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.from_json:
        R = json.loads((out / "results.json").read_text())
        plot_work_precision(R, out / "work_precision.png")
        plot_branches(R["compare"]["fig6a"], R["compare"]["fig7a"], R["compare"]["fig6a_400"],
                      R["compare"]["fig7a_400"], out / "branches.png")
        write_report(R, out / "REPORT.md")
        return 0
    if args.fig7a:
        fig7a_only(out, lambda msg: print(msg, flush=True))
        return 0
    quick = args.quick
    out.mkdir(parents=True, exist_ok=True)
    T0 = time.perf_counter()
    R = dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), load_start=load(),
             machine=f"{platform.machine()} {platform.system()}", cpus=os.cpu_count(), quick=quick)

    def log(msg):
        print(msg, flush=True)

    fc = make_parameters("smooth", "frictional-collisional", theta=15.0)      # default law
    fc_reg = make_parameters("smooth", "frictional-collisional", theta=15.0,
                             friction="regularized")
    co = make_parameters("smooth", "collisional", theta=15.0)
    repeats = 3 if quick else 7

    log("exact model (eps -> 0): Table 3 by the collocation peer with exact locking")
    exact = exact_table3(fc)
    log("  " + ", ".join(f"{k} {v:.10f}" for k, v in exact["values"].items())
        + f" ({exact['nodes']} nodes)")
    log("AUTO-07p peer (exact locking), NTST sweep")
    R["auto"] = auto_section(fc, exact["values"], 1 if quick else 3, log)
    if "skipped" in R["auto"]:
        log("  exact folds and extrema from the collocation peer instead (tol 1e-6)")
        _, _, ev, _ = peer_branch(fc, 1e-6, xatol=1e-9)
        folds = sorted((e["depth"] for e in ev if e["kind"] == "fold"), reverse=True)
        ext = {e["kind"]: e["mdot"] for e in ev if e["kind"] in ("max", "min")}
        exact_branch = dict(fold_upper=folds[0], fold_lower=folds[1], mdot_max=ext["max"],
                            mdot_min=ext["min"], source="collocation peer, exact locking, tol 1e-6")
    else:
        exact_branch = {k: R["auto"]["reference"][k]
                        for k in ("fold_upper", "fold_lower", "mdot_max", "mdot_min")}
        exact_branch["source"] = f"AUTO-07p, exact locking, {R['auto']['reference_is']}"
    ref_events = exact_events(exact_branch)
    R["exact"] = dict(table3=exact["values"], table3_nodes=exact["nodes"], branch=exact_branch)
    R["cli_steady"] = {law: granflow_cli_steady(law) for law in ("inverse", "regularized")}

    # discretization references: each law at its eps on 4x the finest P2 mesh
    finest = 200 if quick else 400
    refs = {}
    for prm in (fc, fc_reg):
        log(f"discretization reference ({prm.friction}, eps {prm.eps:g}): P2 {4 * finest} cells")
        base = SteadyStates(prm, Discretization(cells=finest))
        fe_solve_depth(base, TABLE3)
        ref_chute = fe_refine(prm, base, Discretization(cells=4 * finest), TABLE3)
        v = ref_chute.model.evaluate()
        refs[prm.friction] = dict(cells=4 * finest, mdot=v["mdot"], eps=prm.eps,
                                  values={k: v[k] for k in TABLE3_KEYS},
                                  fields=fe_fields(ref_chute.model, XI_SAMPLES))
        refs[prm.friction]["regularization_err"] = {
            k: abs(v[k] / exact["values"][k] - 1) for k in TABLE3_KEYS}

    log("steady FE")
    if quick:
        configs = [(2, c, 4.0, c == 100) for c in (50, 100, 200)] + [(1, 200, 4.0, False)]
        configs_reg = [(2, c, 4.0, False) for c in (100, 200)]
    else:
        configs = ([(1, c, g, g == 4.0) for g in (0.0, 4.0, 8.0) for c in (100, 200, 400, 800)]
                   + [(2, c, g, g == 4.0) for g in (0.0, 4.0, 8.0) for c in (25, 50, 100, 200, 400)])
        configs_reg = [(2, c, 4.0, False) for c in (25, 50, 100, 200, 400)]
    R["steady_fe"] = (steady_fe(fc, configs, refs[fc.friction], exact, repeats, log)
                      + steady_fe(fc_reg, configs_reg, refs[fc_reg.friction], exact, repeats, log))

    log("steady peer (exact locking)")
    tols = (1e-3, 1e-5) if quick else (1e-3, 1e-4, 1e-5)
    R["steady_peer"] = steady_peer(fc, tols, exact, max(3, repeats // 2), log)
    R["reference"] = {law: {k: v for k, v in r.items() if k != "fields"}
                      for law, r in refs.items()}

    log("branches")
    rows, reference, fe7_points, fe7_fine = fe_branch_rows(fc, fc_reg, ref_events, quick, log)
    branch = dict(exact=exact_branch, reference=reference)
    for tol in ((1e-5,) if quick else (1e-5, 1e-6)):
        t, br, events, peer = peer_branch(fc, tol)
        row = dict(solver="peer", friction="exact", setting=f"tol {tol:.0e}, Brent xtol 1e-7",
                   time_s=t[0], cpu_s=t[1], points=len(br), stop=peer.stalled or "left [1, 30]",
                   **fold_errors(events, ref_events))
        log(f"  peer tol {tol:.0e}: {t[0]:.2f} s (cpu {t[1]:.2f}), {len(br)} points, fold err "
            f"{fmt(row.get('fold_err'))}")
        rows.append(row)
    branch["rows"] = rows
    log("granflow branch --from 1 --to 30 (defaults) as a process, side by side with AUTO-07p")
    R["load_side_by_side"] = load()
    reps = 1 if quick else 2
    branch["bare_import"] = bare_import(reps)
    branch["cli"] = [granflow_cli_branch(law, ref_events, reps, log)
                     for law in ("inverse", "regularized")]
    branch["cli"].append(granflow_cli_branch("inverse", ref_events, reps, log,
                                             ("--degree", str(DELIVERABLE[0]),
                                              "--cells", str(DELIVERABLE[1]))))
    log("granflow branch --tol: the mesh chosen for a tolerance")
    branch["tol"] = [granflow_cli_branch("inverse", ref_events, 0, log, ("--tol", f"{tol:g}"))
                     for tol in ((1e-3,) if quick else BRANCH_TOLS)]
    R["branch"] = branch

    log("cold steady processes against the bare import")
    R["cold_steady"] = cold_steady(1 if quick else 3, log)

    log("peer vs FE along Fig 6a and Fig 7a")
    _, res6 = fe_branch(co, Discretization())
    _, res6_fine = fe_branch(co, Discretization(cells=400))
    R["compare"] = {"fig6a": compare_branch(co, res6["points"], 1e-6, 0.02, log),
                    "fig7a": compare_branch(fc_reg, fe7_points, 1e-6, 0.0, log),
                    "fig6a_400": compare_branch(co, res6_fine["points"], 1e-6, 0.02, log),
                    "fig7a_400": compare_branch(fc_reg, fe7_fine, 1e-6, 0.0, log)}
    spots = []
    for name, key, prm in (("Fig 6a", "fig6a_400", co), ("Fig 7a", "fig7a_400", fc_reg)):
        rows_ = R["compare"][key]["rows"]
        worst = max(rows_, key=lambda r: abs(r["mdot"][1] / r["mdot"][0] - 1))
        try:
            spots.append(dict(name=name, **spot_check(prm, worst["depth"][0], worst["mdot"][0],
                                                      log)))
        except (PeerError, ConvergenceError, NoSteadyState) as err:
            log(f"  spot check {name} failed: {err}")
    R["compare"]["spot"] = spots

    log("profiles")
    R["profile"] = profile_hot_path(fc, Discretization())
    log("transient")
    R["transient"] = transient_section(quick, log)

    R["targets"] = targets_of(R, rows)
    R["load_end"] = load()
    R["runtime_s"] = time.perf_counter() - T0

    (out / "results.json").write_text(json.dumps(R, indent=1, default=float))
    plot_work_precision(R, out / "work_precision.png")
    plot_branches(R["compare"]["fig6a"], R["compare"]["fig7a"], R["compare"]["fig6a_400"],
                  R["compare"]["fig7a_400"], out / "branches.png")
    write_report(R, out / "REPORT.md")
    for row in R["targets"]:
        log(f"TARGET {row['target']}: {row['measured']} -> {'met' if row['met'] else 'MISSED'}")
    log(f"done in {R['runtime_s']:.0f} s; report {out / 'REPORT.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
