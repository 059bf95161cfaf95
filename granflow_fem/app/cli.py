"""The ``granflow`` command line: steady states, branches, time stepping, stability, Haff's
analytic theory, the explicit locked flow and the regime atlas.

Exit status: 0 done; 1 the run failed or there is no steady state (the reason on stderr, and
in the JSON with --json); 2 bad input (the option or file is named); 130 interrupted by Ctrl-C
or kill (what was kept is listed); 141 stdout closed by its reader (``| head``), quietly.
Every output goes through :mod:`granflow_fem.io`; see docs/cli.md."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

from .. import __version__
from .. import _interrupted_at_start_up
from .. import load_solver_stack

_STOP = (signal.SIGINT, signal.SIGTERM)
_SIGNALS: list[int] = []     # SIGINT/SIGTERM received (PETSc wraps the KeyboardInterrupt)
_READY = False               # main() has started the subcommand (before: start-up)


def _on_signal(signum: int, frame) -> None:
    """SIGINT/SIGTERM: end the run as Ctrl-C does, once (a second signal is ignored while the
    outputs are closed and the summary written).  During start-up (imports of compiled
    modules, where a KeyboardInterrupt can crash the interpreter at exit) exit at once:
    nothing has been computed."""
    if not _READY:
        _interrupted_at_start_up(signum, frame)
    _SIGNALS.append(signum)
    for s in _STOP:
        signal.signal(s, signal.SIG_IGN)
    raise KeyboardInterrupt


if Path(sys.argv[0]).name == "cli.py":     # python -m granflow_fem.cli (see __init__)
    for _s in _STOP:
        signal.signal(_s, _on_signal)

import numpy as np  # noqa: E402

from ..core.errors import (ConvergenceError, NoSteadyState, ParameterError,  # noqa: E402
                           ToleranceNotMet)
from ..core.files import load_npz, output_path  # noqa: E402
from ..core.parameters import (BRANCH_COLUMNS, FRICTION_LAWS, THEORIES, UNITS,  # noqa: E402
                               make_parameters)
from ..io.console import Progress, clean, emit  # noqa: E402
from ..io.tables import CheckpointExport, CsvSeries, read_csv_columns  # noqa: E402
from ..io.xdmf import ProfileSeries, load_h5py  # noqa: E402

# parameter overrides: option name -> (Parameters field, help)
_OVERRIDES = {
    "theta": ("theta", "inclination of the plane [deg]"),
    "e": ("e", "particle-particle restitution coefficient"),
    "e-w": ("e_w", "particle-wall restitution coefficient"),
    "phi": ("phi", "internal friction angle [deg]"),
    "delta": ("delta", "wall friction angle [deg]"),
    "specularity": ("specularity", "specularity phi' of wall collisions"),
    "nu0": ("nu0", "maximum volume fraction"),
    "nu-min": ("nu_min", "volume fraction where friction sets in"),
    "rho-p": ("rho_p", "particle density [g/cm^3, or kg/m^3 with --units si]"),
    "d": ("d", "particle diameter [cm, or m with --units si]"),
    "Fr": ("Fr", "frictional stress coefficient of eq. 14 [g/(cm s^2), or Pa with --units si]"),
    "p": ("p", "exponent p of eq. 14"),
    "n": ("n", "exponent n of eq. 14"),
    "g": ("g", "gravity [cm/s^2, or m/s^2 with --units si]"),
    "pf": ("p_f", "scale of the frictional stresses (0 collisional, 1 frictional-collisional)"),
    "k-surface": ("k_surface", "exponent k of the free-surface load (pi/6)(nu_s/nu0)^k"),
    "eps": ("eps", "width of the Coulomb friction law: relative to the normal stress with "
                   "--friction inverse (default 1e-6), a shear rate with regularized (1e-4)"),
}


def _parameter_options(p: argparse.ArgumentParser, theory: bool = True) -> None:
    g = p.add_argument_group("physical parameters (defaults: the paper's Table 1)")
    g.add_argument("--plane", choices=["smooth", "rough"], default="smooth",
                   help="parameter set of Table 1 (default smooth)")
    if theory:
        g.add_argument("--theory", choices=["collisional", "frictional-collisional"],
                       help="p_f = 0 or 1 (default frictional-collisional)")
    g.add_argument("--units", choices=sorted(UNITS), default="cgs",
                   help="units of the dimensional overrides rho_p, d, Fr, g (default cgs)")
    g.add_argument("--friction", choices=list(FRICTION_LAWS), default="inverse",
                   help="Coulomb friction law: 'inverse' solves it for the shear rate with the "
                        "shear stress as an unknown (exact locking, O(eps^2)); 'regularized' is "
                        "the forward law smoothed at O(eps) (default %(default)s)")
    for opt, (name, text) in _OVERRIDES.items():
        if opt == "pf" and not theory:
            continue
        g.add_argument(f"--{opt}", dest=name, type=float, default=15.0 if name == "theta" else None,
                       help=text + (" (default 15)" if name == "theta" else ""))


def _params(args: argparse.Namespace):
    theory = getattr(args, "theory", None)
    if theory is not None and args.p_f is not None and args.p_f != THEORIES[theory]:
        raise ParameterError(f"--pf {args.p_f:g} contradicts --theory {theory} (p_f = "
                             f"{THEORIES[theory]:g}); give one of them")
    over = {name: getattr(args, name, None) for _, (name, _) in _OVERRIDES.items()}
    return make_parameters(args.plane, theory, args.units, args.friction, **over)


def _where(args: argparse.Namespace) -> str:
    """The parameters of a run, for failure messages (what was being solved)."""
    p = _params(args)
    target = [f"{k} = {getattr(args, k)}" for k in ("depth", "holdup")
              if getattr(args, k, None) is not None]
    return (f"[{args.plane} plane, theta = {p.theta:g} deg, p_f = {p.p_f:g}, e = {p.e:g}, "
            f"e_w = {p.e_w:g}, specularity = {p.specularity:g}" + "".join(", " + t for t in target)
            + "]")


# --- exit statuses and failures -----------------------------------------------------------------
EXIT_DONE, EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_PIPE = 0, 1, 2, 130, 141
MAX_CELLS = 20000      # mesh cells accepted (a steady state on 8000 P2 cells: 0.42 GB, 5 min)
MAX_DEPTH = 1e4        # h/d, hold-up and feed bound: the transient calls deeper layers runaway
MAX_STEPS = 100000     # time steps of one transient run
CHECKPOINT_INTERVAL = 2.0    # s between checkpoints of a branch (and at every stop)
CELLS, RTOL = 200, 1e-4      # --cells of every mesh subcommand; transient --rtol
RELAX_RANGE = (1e-3, 1e9)    # relaxation length L~ of the fed chute [particle diameters]


class Failed(Exception):
    """A run that ended without its result (exit status 1): the message says why; ``result``
    is the summary printed with --json."""

    def __init__(self, message: str, result: dict | None = None) -> None:
        super().__init__(message)
        self.result = result


def _interrupted(err: BaseException) -> bool:
    """True for Ctrl-C/kill, also when it reached us wrapped in a PETSc or solver error."""
    return isinstance(err, KeyboardInterrupt) or bool(_SIGNALS)


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ParameterError(message)


def _positive(option: str, value: float | None, upper: float = math.inf) -> None:
    """A finite positive option value (None: not given), at most ``upper``."""
    if value is not None:
        _check(math.isfinite(value) and value > 0, f"{option} = {value} must be positive")
        _check(value <= upper, f"{option} = {value:g} is above {upper:g}")


def _common_checks(args: argparse.Namespace) -> None:
    """Options that several subcommands share."""
    if getattr(args, "cells", None) is not None:
        _check(args.cells <= MAX_CELLS, f"cells = {args.cells} is above {MAX_CELLS} (memory and "
               "time grow with the cells; 200-2000 resolve the paper's layers)")
    for name in ("depth", "holdup"):
        _positive(name, getattr(args, name, None), MAX_DEPTH)
    eps = getattr(args, "eps", None)
    _check(eps is None or eps < 1, f"eps = {eps} must be below 1 (a smoothing width: 1e-6 "
           "relative to the normal stress for --friction inverse, 1e-4 for regularized)")
    relax = getattr(args, "relax", None)
    _check(relax is None or RELAX_RANGE[0] <= relax <= RELAX_RANGE[1],
           f"relax = {relax} must be between {RELAX_RANGE[0]:g} and {RELAX_RANGE[1]:g} "
           "particle diameters")
    near = getattr(args, "near_mdot", None)
    _check(near is None or math.isfinite(near), f"near-mdot = {near} must be finite")


def _finite(out: dict, keys: Sequence[str], what: str) -> None:
    """Refuse a result with a non-finite value (NaN/inf is a failure, never a result)."""
    bad = [k for k in keys if not (isinstance(out.get(k), (int, float)) and
                                   math.isfinite(out[k]))]
    if bad:
        raise Failed(f"{what}: non-finite {', '.join(bad)}", dict(out, converged=False))


# --- steady, stability ---------------------------------------------------------------------------
def _steady_state(args: argparse.Namespace, check: tuple = ()):
    """The chute and its steady state at --depth or --holdup (exactly one), from a cold start;
    ``check`` are extra (condition, message) input checks.  Raises Failed when not found."""
    from ..chute.steady import Chute, solve_to_tolerance
    from ..discretize.model import Discretization

    _check((args.depth is None) != (args.holdup is None), "give exactly one of --depth and "
           "--holdup")
    for bad, message in check:
        _check(not bad, message)
    parameter = "depth" if args.depth is not None else "H"
    target = args.depth if args.depth is not None else args.holdup
    tol = getattr(args, "tol", None)
    _check(tol is None or (math.isfinite(tol) and 0 < tol < 1), f"tol = {tol} must be in (0, 1)")
    try:
        if tol is not None:          # the mesh is chosen to meet the tolerance on mdot*
            with Progress().ticking(f"{args.command}: solving to tol {tol:g}"):
                return solve_to_tolerance(_params(args), parameter, target, tol,
                                          args.near_mdot, args.degree)
        chute = Chute(_params(args), Discretization(cells=args.cells, degree=args.degree))
        with Progress().ticking(f"{args.command}: solving on {args.cells} cells"):
            return chute, chute.solve(parameter, target, near_mdot=args.near_mdot)
    except (NoSteadyState, ConvergenceError) as err:
        if _interrupted(err):
            raise KeyboardInterrupt from err
        raise Failed(str(err), {"converged": False, "reason": str(err)}) from err


def cmd_steady(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    chute, sol = _steady_state(args)
    out = dict(sol.values, converged=True, newton_iterations=sol.newton_iterations,
               solution_index=sol.index,
               solutions_found=[{k: c[k] for k in ("depth", "holdup", "mdot")} for c in sol.candidates],
               theory=(args.theory or "frictional-collisional") if args.p_f is None
               else f"p_f={args.p_f}",
               friction=args.friction, cells=chute.model.disc.cells, degree=args.degree,
               error_estimate=sol.error_estimate, wall_time_s=time.perf_counter() - t0)
    _finite(out, BRANCH_COLUMNS, "steady state")
    if args.profiles:
        prof = chute.model.profiles()
        out["profiles"] = {"y_over_h": prof["y_over_h"], "nu": prof["nu"], "u_star": prof["u_star"],
                           "T_star": prof["T"],
                           "normal_stress_collisional": prof["normal_stress_collisional"],
                           "normal_stress_frictional": prof["normal_stress_frictional"]}
    emit(out, args.json)
    return EXIT_DONE


def _growth_rates(flow, nev: int) -> np.ndarray:
    """flow.growth_rates, a failure of the eigenvalue solver reported as such."""
    from petsc4py import PETSc

    try:
        with Progress().ticking("stability: eigenvalues"):
            return flow.growth_rates(nev=nev)
    except (PETSc.Error, SystemError, ArithmeticError) as err:
        if _interrupted(err):
            raise KeyboardInterrupt from err
        raise Failed(f"the eigenvalue solver (SLEPc) failed at this state: "
                     f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None


def _spacetime_frames(path: str | None) -> list | None:
    """The list that collects (t~, profiles) for --spacetime, after checking the format."""
    from ..io.spacetime import check_format

    if path is None:
        return None
    try:
        check_format(path)
    except ValueError as err:
        raise ParameterError(f"--spacetime: {err}") from None
    output_path(path, "--spacetime")
    return []


def cmd_stability(args: argparse.Namespace) -> int:
    from ..chute.transient import ChuteFlow
    from ..discretize.model import ChuteModel

    chute, sol = _steady_state(args, check=((args.nev < 1, f"nev = {args.nev} must be at least 1"),))
    fed = args.relax is not None
    model = chute.model
    if args.normal_inertia:          # the same steady state, with the normal momentum (5b)
        model = ChuteModel(chute.params, chute.model.disc, normal_inertia=True)
        model.load_state(chute.model)
    flow = ChuteFlow(model, fed=fed)
    if fed:
        flow.set_feed(sol.values["mdot"], args.relax)
    if args.normal_inertia:
        flow.settle()
    sigma = _growth_rates(flow, args.nev)
    v = sol.values
    out = dict(growth_rate=float(sigma[0].real), stable=bool(sigma[0].real < 0),
               eigenvalues=[{"real": float(s.real), "imag": float(s.imag)} for s in sigma],
               depth=v["depth"], holdup=v["holdup"], mdot=v["mdot"],
               chute="fed" if fed else "closed", relax=args.relax,
               model="5b" if args.normal_inertia else "5a", friction=args.friction)
    _finite(out, ("growth_rate", "depth", "holdup", "mdot"), "stability")
    emit(out, args.json)
    return EXIT_DONE


# --- branch --------------------------------------------------------------------------------------
def _branch_setup(args: argparse.Namespace) -> tuple[dict, dict]:
    """Check the branch arguments; the keyword arguments of Chute.branch and the run's
    defining arguments (those a resumed run must repeat)."""
    depth_like = args.parameter in ("depth", "holdup")
    if depth_like:
        _check(args.depth is None and args.holdup is None, "--depth/--holdup fix the depth or "
               f"hold-up of a parameter branch; a {args.parameter} branch takes --from/--to only")
        args.lower = 1.0 if args.lower is None else args.lower
        args.upper = 30.0 if args.upper is None else args.upper
        for option, value in (("from", args.lower), ("to", args.upper)):
            _positive(option, value, MAX_DEPTH)
    else:
        _check((args.depth is None) != (args.holdup is None), f"a {args.parameter} branch needs "
               "exactly one of --depth and --holdup (held fixed)")
        _check(args.lower is not None and args.upper is not None,
               f"a {args.parameter} branch needs --from and --to")
    _check(args.max_points is None or args.max_points >= 1,
           f"max-points = {args.max_points} must be at least 1")
    _check(args.tol is None or (math.isfinite(args.tol) and 0 < args.tol < 1),
           f"tol = {args.tol} must be in (0, 1)")
    _check(args.relax is None or args.stability, "--relax sets the fed chute of --stability; "
           "give --stability too")
    kw = dict(parameter=args.parameter)
    if not depth_like:
        kw.update(hold="depth" if args.depth is not None else "H",
                  at=args.depth if args.depth is not None else args.holdup)
    run = {k: v for k, v in vars(args).items()
           if k not in ("func", "command", "out", "json", "resume", "max_points")}
    return kw, run


BRANCH_STATE_KEYS = ("X", "tangent", "s", "newton_its", "step", "meta")


def _branch_resume(state: str, run: dict):
    """The checkpoint point and meta of --resume, checked against this run's arguments."""
    from ..solvers.continuation import load_checkpoint

    _check(Path(state).is_file(), f"--resume: no checkpoint {state} (from an earlier run with "
           f"--out {state.removesuffix('.state.npz')})")
    data = load_npz(state, BRANCH_STATE_KEYS, "--resume")
    _check(np.all(np.isfinite(data["X"])) and np.all(np.isfinite(data["tangent"])),
           f"--resume {state}: the checkpoint state is not finite")
    try:
        resume, meta = load_checkpoint(state)
        meta["args"], meta["points"], meta["events"]
    except (ValueError, KeyError, TypeError):
        raise ParameterError(f"--resume {state}: not a checkpoint of this granflow version"
                             ) from None
    old = json.loads(json.dumps(run))
    if meta["args"] != old:
        diff = ", ".join(f"{k} {meta['args'].get(k)!r} -> {old.get(k)!r}"
                         for k in sorted(set(meta["args"]) | set(old))
                         if meta["args"].get(k) != old.get(k))
        raise ParameterError(f"--resume with other arguments than the run in {state}: {diff}")
    return resume, meta


def _next_cells(history: list[tuple[int, float]], cells: int, estimate: float, tol: float,
                degree: int) -> int:
    """The cells of the next --tol pass: the error estimate taken to fall as N^-p, p observed
    between the last two passes (at first degree + 1, the order of the FE error in mdot*),
    aiming at tol / 1.2^p; at most 4x the cells at a time (2x after a failed check)."""
    if not math.isfinite(estimate):
        return 2 * cells
    p = degree + 1.0
    if len(history) >= 2 and history[-2][1] > history[-1][1] > 0:
        (n0, e0), (n1, e1) = history[-2:]
        p = min(max(math.log(e0 / e1) / math.log(n1 / n0), 1.0), 2.0 * (degree + 1))
    return math.ceil(cells * min(1.2 * (estimate / tol) ** (1.0 / p), 4.0))


def cmd_branch(args: argparse.Namespace) -> int:
    from petsc4py import PETSc

    from ..chute.branch import BranchRecorder, branch_growth
    from ..chute.steady import BranchMarks, Chute
    from ..discretize.model import TOL_CELLS, Discretization
    from ..solvers.continuation import save_checkpoint

    kw, run = _branch_setup(args)
    params = _params(args)
    output_path(args.out, "--out")
    label = args.parameter
    columns = tuple(dict.fromkeys((label,) + BRANCH_COLUMNS))
    fold_keys = tuple(dict.fromkeys((label, "depth", "mdot", "holdup")))
    where_keys = tuple(dict.fromkeys((label, "depth")))
    state = args.out + ".state.npz"        # checkpoint: the last point, for --resume
    tol = args.tol
    meta = {"args": run, "points": 0, "events": [], "summary": None,
            "cells": TOL_CELLS[0] if tol is not None else args.cells}
    resume = None
    if args.resume:
        resume, meta = _branch_resume(state, run)
        if meta["summary"] is not None:        # that run had finished: nothing to add
            emit(dict(meta["summary"], wall_time_s=0.0), args.json)
            return EXIT_DONE if meta["summary"]["completed"] else EXIT_FAILED
        _check("cells" in meta, f"--resume {state}: not a checkpoint of this granflow version")
    progress = Progress()
    t0 = time.perf_counter()
    estimate, history = None, []
    while True:                            # one pass; with --tol until the mesh meets it
        disc = Discretization(cells=meta["cells"], degree=args.degree)
        chute = Chute(params, disc)
        marks = BranchMarks()
        items = marks.watch(chute.branch(args.lower, args.upper, resume=resume, **kw))
        growth = branch_growth(chute, label, kw.get("hold"), args.relax) if args.stability \
            else None
        record = BranchRecorder(growth, meta["events"], meta["points"])
        status, reason, completed = EXIT_DONE, None, True
        table = CsvSeries(args.out, columns + (("growth_rate", "stable") if growth else ())
                          + ("newton_iterations",),
                          keep=meta["points"] if resume is not None else None, option="--out")
        if resume is None:                     # the checkpoint of the CSV just replaced
            Path(state).unlink(missing_ok=True)
        saved = time.monotonic()

        def checkpoint() -> None:
            """The last point and the events before it (those after it are found again)."""
            events = [e for e in record.events if e["index"] < record.points - 1]
            save_checkpoint(state, record.last, dict(meta, points=record.points, events=events))

        try:
            for item in items:
                v = record.add(item)
                if v is None:
                    continue
                table.write(dict(v, newton_iterations=item.newton_its))
                if time.monotonic() - saved >= CHECKPOINT_INTERVAL:
                    checkpoint()
                    saved = time.monotonic()
                progress.update(f"branch: {record.points} points on {disc.cells} cells, {label} "
                                f"= {v[label]:.6g}, h/d = {v['depth']:.4f}, mdot* = "
                                f"{v['mdot']:.4f}, folds {len(record.of_kind('fold'))}, "
                                f"{time.perf_counter() - t0:.1f} s")
                if args.max_points is not None and record.points >= args.max_points:
                    completed, reason = False, (f"stopped after {record.points} points "
                                                "(--max-points); --resume continues")
                    checkpoint()
                    break
            if completed and tol is not None:
                if resume is not None:     # the events before the checkpoint, found again
                    marks = BranchMarks()
                    for _ in marks.watch(Chute(params, disc).branch(args.lower, args.upper,
                                                                    **kw)):
                        pass
                progress.update(f"branch: checking {disc.cells} cells against "
                                f"{2 * disc.cells}")
                finer = Chute(params, Discretization(cells=2 * disc.cells, degree=args.degree))
                # the change to twice the cells bounds the error of this mesh when the error
                # falls at least as 1/N: error_N <= change + error_2N <= change + error_N / 2
                estimate = 2.0 * finer.branch_change(chute, label, kw.get("hold"), marks)
        except BaseException as err:
            if _interrupted(err):
                status, reason = EXIT_INTERRUPTED, "interrupted"
            elif isinstance(err, (ConvergenceError, NoSteadyState)):
                status, reason = EXIT_FAILED, str(err)
            elif isinstance(err, (PETSc.Error, SystemError)):    # the eigenvalue solver
                status, reason = EXIT_FAILED, f"the PETSc/SLEPc solve failed: {err}"
            else:
                raise
            completed = False
            if record.last is not None:
                checkpoint()               # where --resume continues (the CSV is cut there)
            resumable = f" (--resume continues from {state})" if Path(state).is_file() else ""
            print(f"\ngranflow branch: stopped early: {reason} {_where(args)}; {record.points} "
                  f"points kept in {args.out}{resumable}", file=sys.stderr)
        finally:
            table.close()
        if not (completed and tol is not None) or estimate <= tol:
            break
        history.append((meta["cells"], estimate))
        cells = _next_cells(history, meta["cells"], estimate, tol, args.degree)
        if cells > TOL_CELLS[1]:
            status, completed = EXIT_FAILED, False
            reason = (f"tol = {tol:g} not met: error estimate {estimate:.3g} on "
                      f"{meta['cells']} cells, and {cells} cells would exceed {TOL_CELLS[1]}")
            break
        meta = {"args": run, "points": 0, "events": [], "summary": None, "cells": cells}
        resume = None
    progress.done()
    reason = reason or record.end
    summary = {"points": record.points, "folds": record.folds(fold_keys),
               "mdot_extrema": record.extrema(where_keys + ("mdot",)), "out": args.out,
               "parameter": label, "completed": completed, "friction": args.friction,
               "cells": meta["cells"], "degree": args.degree, "tol": tol,
               "error_estimate": estimate, "wall_time_s": time.perf_counter() - t0}
    for e in record.of_kind("asymptote"):
        summary["asymptote"] = {k: e["extrapolated"][k] for k in where_keys + ("holdup",)}
    if reason:
        summary["reason"] = reason
    if completed and record.last is not None:   # a --resume of a finished run only reports
        save_checkpoint(state, record.last, dict(meta, points=record.points,
                                                 events=record.events, summary=clean(summary)))
    if args.json:
        emit(summary, True)
    else:
        print(f"{record.points} points written to {args.out} ({meta['cells']} cells"
              + (f", error estimate {estimate:.2g}" if estimate is not None else "")
              + f"); folds at {label} = {[round(f[label], 6) for f in summary['folds']]}; "
              f"mdot* extrema {[(e['kind'], round(e['mdot'], 6)) for e in summary['mdot_extrema']]}"
              + (f"; {reason}" if reason else ""))
    return status


# --- analytic ------------------------------------------------------------------------------------
def cmd_haff(args: argparse.Namespace) -> int:
    from ..physics.analytic import haff

    p = _params(args)
    _check(p.specularity > 0, "specularity = 0: Haff's wall condition (eq. 28) divides by the "
           "specularity; give a positive value")
    out = haff(p)
    if out["case"] is None:
        cases = []
        if out["theta0_deg"] is not None:
            low = math.degrees(math.atan(math.sqrt(out["l"] / out["m"])))
            cases.append(f"Case 1 needs {low:.4g} < theta < theta0 = {out['theta0_deg']:.4g} "
                         "deg (inequality 31, eq. 32)")
        if out["case2_range_deg"] is not None:
            lo, hi = out["case2_range_deg"]
            cases.append(f"Case 2 needs {lo:.4g} < theta < {hi:.4g} deg (inequality 35)")
        reason = (f"no solution of Haff's theory at theta = {p.theta:g} deg: "
                  + ("; ".join(cases) or "neither case has a range"))
        raise Failed(reason, dict(out, reason=reason))
    emit(out, args.json)
    return EXIT_DONE


def cmd_locked(args: argparse.Namespace) -> int:
    from ..physics.analytic import locked_flow

    _check(args.depth is not None, "give --depth")
    try:
        out = locked_flow(_params(args), args.depth)
    except (ValueError, ArithmeticError) as err:
        if isinstance(err, ParameterError) or "no locked flow" in str(err):
            raise
        raise Failed(f"no locked-flow solution at h/d = {args.depth:g} (the explicit formulas "
                     f"break down: {err})") from None
    _finite(out, ("mdot", "T_base", "u_slip", "u_surface", "nu_mean"), "locked flow")
    emit(out, args.json)
    return EXIT_DONE


# --- transient -----------------------------------------------------------------------------------
SERIES_COLUMNS = ("t", "dt", "depth", "holdup", "mdot", "T_base", "kinetic", "thermal",
                  "mass_error", "rate", "newton_iterations")
CHECKPOINT_KEYS = ("times", "states", "dt_next", "fed", "H", "feed", "relax", "cells", "degree")
PROFILE_COLUMNS = ("xi", "nu", "u", "T")


def _read_start(args: argparse.Namespace) -> dict | None:
    """The arrays of a --from checkpoint (.npz) or profile table (.csv), checked before any
    model is built; None for rest and steady."""
    source = args.start
    if source.endswith(".npz"):
        _check(args.holdup is None, "--holdup: a checkpoint (--from .npz) has its own hold-up")
        data = load_npz(source, CHECKPOINT_KEYS, "--from")
        times, states = np.asarray(data["times"], float), np.asarray(data["states"], float)
        _check(times.ndim == 1 and states.ndim == 2 and 1 <= times.size == len(states)
               and np.all(np.diff(times) > 0),
               f"--from {source}: the checkpoint's times are not an increasing series")
        dt_next = float(data["dt_next"])
        _check(np.all(np.isfinite(times)) and np.all(np.isfinite(states)) and
               math.isfinite(dt_next) and dt_next >= 0 and
               all(math.isfinite(float(data[k])) for k in ("H", "feed", "relax")),
               f"--from {source}: the checkpoint holds non-finite values or a negative next step")
        return data
    _check(args.holdup is not None, "--holdup is needed unless --from is a checkpoint (.npz)")
    if source.endswith(".csv"):
        data = read_csv_columns(source, "--from")
        missing = set(PROFILE_COLUMNS) - set(data)
        _check(not missing, f"--from {source}: needs columns xi,nu,u,T (missing "
               f"{sorted(missing)})")
        _check(all(np.all(np.isfinite(data[c])) for c in PROFILE_COLUMNS),
               f"--from {source}: holds non-finite values")
        _check(np.all(np.diff(data["xi"]) > 0) and data["xi"][0] <= 0 and data["xi"][-1] >= 1,
               f"--from {source}: xi must increase from 0 to 1")
        nu0 = _params(args).nu0
        _check(np.all(data["nu"] > 0) and np.all(data["nu"] < nu0) and np.all(data["T"] > 0),
               f"--from {source}: needs 0 < nu < nu0 = {nu0} and T > 0")
        return data
    _check(source in ("rest", "steady"), f"--from {source!r}: use rest, steady, a checkpoint "
           ".npz or a profile .csv (columns xi,nu,u,T)")
    return None


def _initial_state(args: argparse.Namespace, flow, data: dict | None) -> str:
    """Load the initial state named by --from (its arrays ``data`` from _read_start) into the
    flow; returns its description."""
    from ..chute.steady import Chute

    source, m = args.start, flow.model
    if source.endswith(".npz"):
        same_mesh = (int(data["cells"]), int(data["degree"])) == (args.cells, args.degree)
        n = data["states"].shape[1]
        _check(not same_mesh or n == flow.integrator.sys.m,       # else load() says
               f"--from {source}: checkpoint states of {n} unknowns, this run has "
               f"{flow.integrator.sys.m} "
               f"({'with' if args.normal_inertia else 'without'} --normal-inertia)")
        flow.load(source)
        return f"checkpoint {source} at t~ = {flow.integrator.t:g}"
    if source == "rest":
        flow.rest(args.holdup)
    elif source == "steady":
        chute = Chute(m.params, m.disc)
        try:
            chute.solve("H", args.holdup, near_mdot=args.near_mdot)
        except NoSteadyState as err:
            raise Failed(f"--from steady: {err}") from err
        m.load_state(chute.model)
    else:
        m.set_scalar("H", args.holdup)
        m.set_scalar("nu_s", float(data["nu"][-1]))
        m.set_state(*(lambda x, c=c: np.interp(x, data["xi"], data[c]) for c in ("nu", "u", "T")))
    if args.perturb:
        rng = np.random.default_rng(args.seed)
        n = flow.integrator.sys.n
        m.w.x.array[:n] += args.perturb * rng.standard_normal(n)
    flow.reset()
    return source


def _transient_checks(args: argparse.Namespace) -> None:
    from ..solvers.timestep import StepPolicy

    _check(args.until_steady or args.t_final is not None, "give --until-steady and/or --t-final")
    for name in ("t_final", "dt", "dt_max", "rtol", "steady_tol", "tol"):
        _positive(name.replace("_", "-"), getattr(args, name))
    if args.tol is not None:
        _check(args.tol < 1, f"tol = {args.tol:g} must be below 1")
        for option, given in (("--cells", args.cells), ("--rtol", args.rtol),
                              ("--from CK.npz (its mesh)", args.start.endswith(".npz") or None),
                              ("--perturb (noise on the mesh's nodes)", args.perturb or None),
                              ("--scheme ts-pseudo (not time-accurate)",
                               args.scheme == "ts-pseudo" or None)):
            _check(given is None, f"--tol chooses the cells and rtol; {option} contradicts it")
    dt_min = StepPolicy.dt_min
    _check(args.dt >= dt_min, f"dt = {args.dt:g} is below the smallest step {dt_min:g}")
    _check(args.dt <= args.dt_max, f"dt = {args.dt:g} is above dt-max = {args.dt_max:g}")
    _check(args.t_final is None or args.t_final <= MAX_STEPS * args.dt_max,
           f"t-final = {args.t_final} needs more than {MAX_STEPS} steps of dt-max = "
           f"{args.dt_max:g}")
    _check(math.isfinite(args.perturb) and args.perturb >= 0,
           f"perturb = {args.perturb} must be finite and at least 0")
    _check(args.every >= 1, f"every = {args.every} must be at least 1")
    _check(args.checkpoint_every >= 1,
           f"checkpoint-every = {args.checkpoint_every} must be at least 1")
    _check(args.feed is None or (math.isfinite(args.feed) and 0 <= args.feed <= MAX_DEPTH),
           f"feed = {args.feed} must be between 0 and {MAX_DEPTH:g}")
    _check(args.relax is None or args.feed is not None,
           "--relax is the relaxation length of the fed chute; give --feed too")
    _check(args.near_mdot is None or args.start == "steady",
           "--near-mdot picks the state of --from steady")
    outputs = [(o, p) for o, p in (("--csv", args.csv), ("--checkpoint", args.checkpoint),
                                   ("--xdmf", args.xdmf)) if p]
    for option, path in outputs:
        output_path(path, option)
        _check(Path(path).resolve() != Path(args.start).resolve() or option == "--checkpoint",
               f"{option} {path} is the --from file")
    if args.xdmf:
        output_path(Path(args.xdmf).with_suffix(".h5"), "--xdmf")
    paths = [Path(p).resolve() for _, p in outputs]
    _check(len(set(paths)) == len(paths), "--csv, --checkpoint and --xdmf must be different files")


def _transient_ok(args: argparse.Namespace, res, t: float) -> bool:
    """Done: steady when --until-steady asked for it, else --t-final reached."""
    if res is None:
        return False
    if args.until_steady:
        return res.steady
    return t >= args.t_final * (1 - 1e-12)


def _transient_accuracy(args: argparse.Namespace, start):
    """The cells and rtol of a --tol run (dynamics.run_to_tolerance); Failed when not met."""
    from ..chute.transient import run_to_tolerance
    from ..solvers.timestep import StepPolicy

    try:
        with Progress().ticking(f"transient: choosing cells and rtol for tol {args.tol:g}"):
            return run_to_tolerance(start, args.tol, args.scheme, args.t_final or math.inf,
                                    args.until_steady, args.steady_tol,
                                    StepPolicy(dt=args.dt, dt_max=args.dt_max), MAX_STEPS)
    except (ToleranceNotMet, ConvergenceError) as err:
        if _interrupted(err):
            raise KeyboardInterrupt from err
        raise Failed(str(err), {"steady": False, "reason": str(err)}) from err


def cmd_transient(args: argparse.Namespace) -> int:
    from ..chute.transient import ChuteFlow
    from ..discretize.model import ChuteModel, Discretization
    from ..io.spacetime import write_spacetime
    from ..solvers.timestep import StepPolicy

    _transient_checks(args)
    data = _read_start(args)
    fed = args.feed is not None

    def start_on(cells: int) -> tuple[ChuteFlow, str]:
        model = ChuteModel(_params(args), Discretization(cells=cells, degree=args.degree),
                           normal_inertia=args.normal_inertia)
        flow = ChuteFlow(model, fed=fed)
        start = _initial_state(args, flow, data)
        if fed:
            flow.set_feed(args.feed, args.relax)
        return flow, start

    t0 = time.perf_counter()
    accuracy = _transient_accuracy(args, lambda cells: start_on(cells)[0]) \
        if args.tol is not None else None
    args.cells = accuracy.cells if accuracy else args.cells or CELLS
    args.rtol = accuracy.rtol if accuracy else args.rtol or RTOL
    flow, start = start_on(args.cells)
    model = flow.model
    restart = flow.integrator.t if args.start.endswith(".npz") else None
    policy = StepPolicy(dt=args.dt, dt_max=args.dt_max, rtol=args.rtol, atol=args.rtol)
    upto = float(f"{restart:.12g}") if restart is not None else None
    table = CsvSeries(args.csv, SERIES_COLUMNS, keep=None if upto is None else
                      (lambda row: row["t"] <= upto)) if args.csv else None
    series = ProfileSeries(args.xdmf, keep=restart) if args.xdmf else None
    checkpoints = CheckpointExport(args.checkpoint, flow.save, args.checkpoint_every) \
        if args.checkpoint else None
    frames = _spacetime_frames(args.spacetime)
    progress = Progress()
    steps = 0

    def write_profiles(t: float) -> None:
        if series:
            obs = flow.observe()
            series.write(t, dict(model.profiles(), t=t, depth=obs["depth"], mdot=obs["mdot"],
                                 holdup=obs["holdup"]))
        if frames is not None:
            frames.append((t, model.profiles()))

    def on_step(rec) -> None:
        nonlocal steps
        steps += 1
        obs = flow.observe()
        if table:
            table.write(dict(obs, t=rec.t, dt=rec.dt, rate=rec.rate,
                             newton_iterations=rec.newton_its))
        if steps % args.every == 0:
            write_profiles(rec.t)
        if checkpoints:
            checkpoints.step(steps)
        progress.update(f"transient: step {steps}, t~ = {rec.t:.4g}, dt = {rec.dt:.3g}, "
                        f"h/d = {obs['depth']:.4f}, mdot* = {obs['mdot']:.4f}, "
                        f"rate {rec.rate:.2e}")

    res, status = None, EXIT_DONE
    try:
        if not (series and series.keys and series.keys[-1] == restart):
            write_profiles(flow.integrator.t)
        res = flow.run(args.scheme, t_final=args.t_final or math.inf,
                       until_steady=args.until_steady, steady_tol=args.steady_tol,
                       policy=policy, on_step=on_step, max_steps=MAX_STEPS)
        reason = res.reason
        if _SIGNALS:       # the interrupt hit a Newton solve, which counted it as a failure
            res, reason, status = None, "interrupted", EXIT_INTERRUPTED
    except BaseException as err:
        if not _interrupted(err):
            raise
        reason, status = "interrupted", EXIT_INTERRUPTED
    finally:
        progress.done()
    if checkpoints:
        checkpoints.close()
    if (series or frames is not None) and (res is None or steps % args.every) and steps:
        write_profiles(flow.integrator.t)
    spacetime = None
    if frames is not None and len({t for t, _ in frames}) > 1:   # no step taken: no mesh
        spacetime = args.spacetime
        write_spacetime(spacetime, frames)
    for export in (table, series):
        if export:
            export.close()
    obs = flow.observe()
    out = dict(t_final=flow.integrator.t, steps=res.steps if res else steps,
               rejected_steps=res.rejected_steps if res else None, depth=obs["depth"],
               holdup=obs["holdup"], mdot=obs["mdot"], T_base=obs["T_base"],
               steady=bool(res and res.steady), mass_error=obs["mass_error"],
               steady_residual=flow.steady_residual(), reason=reason, scheme=args.scheme,
               start=start, fed=fed, friction=args.friction, cells=args.cells,
               degree=args.degree, rtol=args.rtol, tol=args.tol,
               error_estimate=accuracy.estimate if accuracy else None,
               error_estimate_space=accuracy.space if accuracy else None,
               error_estimate_time=accuracy.time if accuracy else None,
               wall_time_s=time.perf_counter() - t0,
               xdmf=str(series.path) if series else None, csv=args.csv,
               checkpoint=args.checkpoint, spacetime=spacetime)
    kept = ", ".join(p for p in (args.csv, out["xdmf"], args.checkpoint, spacetime)
                     if p) or "nothing"
    if status == EXIT_INTERRUPTED:
        print(f"\ngranflow transient: interrupted at t~ = {out['t_final']:.6g} after {steps} "
              f"steps; kept {kept}", file=sys.stderr)
    elif not all(math.isfinite(obs[k]) for k in ("depth", "mdot", "T_base")):
        status = EXIT_FAILED
        print(f"granflow transient: the state is not finite ({reason}) {_where(args)}",
              file=sys.stderr)
    elif not _transient_ok(args, res, out["t_final"]):
        status = EXIT_FAILED
        what = "not steady" if args.until_steady else \
            f"stopped at t~ = {out['t_final']:.6g} before --t-final {args.t_final:g}"
        print(f"granflow transient: {what}: {reason} {_where(args)}", file=sys.stderr)
    emit(out, args.json)
    return status


def _subcommand(sub, func, name: str, help: str, description: str, theory: bool = True,
                mesh: bool = False) -> argparse.ArgumentParser:
    """A subcommand with the parameter options, --json and (if asked) the mesh options (a
    finite-element subcommand: it compiles forms)."""
    p = sub.add_parser(name, help=help, description=description)
    _parameter_options(p, theory)
    if mesh:
        p.add_argument("--cells", type=int, default=CELLS, help="cells in the mass coordinate "
                       f"(default {CELLS}, at most {MAX_CELLS})")
        p.add_argument("--degree", type=int, default=2, choices=[1, 2, 3], help="Lagrange degree")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=func, jit=mesh)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granflow",
        description="Fully developed granular flow down an inclined plane (Anderson & Jackson "
                    "1992): finite-element steady states and branches, time stepping, linear "
                    "stability, Haff's analytic theory, the explicit locked-flow solution and the regime atlas. Results are dimensionless as in the paper: "
                    "depth h/d, hold-up H = mass per area/(rho_p d), mdot* = mdot/(rho_p "
                    "sqrt(g d^3)), u* = u/sqrt(g h sin theta), T* = T/(g d cos theta).")
    parser.add_argument("--version", action="version", version=f"granflow {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = _subcommand(sub, cmd_steady, "steady", "steady state at a given depth or hold-up",
                    "Steady fully developed flow at a given depth h/d or hold-up H, found from a "
                    "cold start by continuation from a thin layer.", mesh=True)
    grp = p.add_argument_group("target (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H (mass per unit area / (rho_p d))")
    p.add_argument("--near-mdot", type=float, help="where several steady states share the target, "
                   "pick the one with mdot* nearest this value (default: the first one met on "
                   "the branch from a thin layer)")
    p.add_argument("--profiles", action="store_true", help="include the profiles in the output")
    p.add_argument("--tol", type=float, help="relative accuracy of mdot*: the cells are chosen "
                   "(doubled from 25 until two meshes agree to REL; overrides --cells) and the "
                   "JSON reports error_estimate")

    p = _subcommand(sub, cmd_branch, "branch", "steady branch by arclength continuation in "
                    "depth or a parameter", "The steady branch from --from to --to through its "
                    "folds, in depth h/d (default: from h/d = FROM upward until h/d leaves "
                    "[FROM, TO]), hold-up or a physical parameter at fixed depth or hold-up; each "
                    "point is written to the CSV as it is found; OUT.state.npz is checkpointed "
                    "every 2 s and at every stop (an interrupted run keeps the points, and "
                    "--resume continues it).", mesh=True)
    p.add_argument("--parameter", default="depth",
                   choices=["depth", "holdup", "theta", "pf", "e", "e_w", "specularity", "phi",
                            "delta"],
                   help="continuation parameter (default depth); theta, phi, delta in degrees; "
                   "a physical parameter overrides its option (e.g. --theta) along the branch")
    p.add_argument("--from", dest="lower", type=float, default=None,
                   help="first value of the parameter (depth: default 1)")
    p.add_argument("--to", dest="upper", type=float, default=None,
                   help="last value of the parameter (depth: default 30); below --from the "
                   "branch is traced downward")
    grp = p.add_argument_group("held fixed on a parameter branch (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H")
    p.add_argument("--out", default="branch.csv", help="CSV file (default branch.csv)")
    p.add_argument("--resume", action="store_true", help="continue the interrupted run of the "
                   "same arguments from the checkpoint OUT.state.npz")
    p.add_argument("--max-points", type=int, default=None,
                   help="stop after this many points in the CSV (--resume continues)")
    p.add_argument("--tol", type=float, help="relative accuracy of what the branch reports "
                   "(mdot* at its ends, folds and extrema; the parameter at its folds): traced "
                   "on 25 cells, checked against twice the cells and traced again on more until "
                   "the estimate meets REL (overrides --cells); the JSON reports error_estimate")
    p.add_argument("--stability", action="store_true", help="add columns growth_rate (rightmost "
                   "eigenvalue, unit sqrt(g cos theta/d)) and stable (1/0) of every point")
    p.add_argument("--relax", type=float, help="with --stability: fed chute (docs/model.md §5c) "
                   "with this relaxation length L~ (default: closed chute, H fixed)")

    _subcommand(sub, cmd_haff, "haff", "Haff's high-density theory (paper section 3)",
                "Case, limiting inclination theta0 (eq. 32), depth (eq. 30) and the constants "
                "L, M, l, m of eqs. (25), (28).", theory=False)
    p = _subcommand(sub, cmd_locked, "locked", "explicit locked-flow solution (Appendix A9-A22)",
                    "The paper's explicit solution for dense 'locked' flow with the Table-2 "
                    "(g0 >> 1) functions.", theory=False)
    p.add_argument("--depth", type=float, required=True, help="layer depth h/d")

    p = _subcommand(sub, cmd_transient, "transient", "time stepping of the transient equations",
                    "Integrate the equations of docs/model.md §5a in time from an initial "
                    "state, implicitly (adaptive BE/BDF2 or PETSc TS), to a final time or until "
                    "steady (RMS of dX/dt~ below --steady-tol). Time t~ in units "
                    "sqrt(d/(g cos theta)).", mesh=True)
    p.add_argument("--holdup", type=float, help="hold-up H (closed chute: fixed; fed: initial)")
    p.add_argument("--from", dest="start", default="rest", help="initial state: rest, steady "
                   "(the steady state at --holdup), a checkpoint .npz, or a profile .csv with "
                   "columns xi,nu,u,T (default rest)")
    p.add_argument("--near-mdot", type=float, help="with --from steady: the state nearest this mdot*")
    p.add_argument("--perturb", type=float, default=0.0, help="add this amplitude of random "
                   "noise to the transformed initial state (z, u~, ln T*)")
    p.add_argument("--seed", type=int, default=0, help="seed of --perturb")
    p.add_argument("--scheme", choices=["be", "bdf2", "ts-bdf", "ts-arkimex", "ts-pseudo"],
                   default="bdf2", help="time scheme (default bdf2)")
    p.add_argument("--until-steady", action="store_true", help="stop when steady")
    p.add_argument("--t-final", type=float, help="final time t~ (a cap with --until-steady)")
    p.add_argument("--dt", type=float, default=1e-3, help="first time step (default 1e-3)")
    p.add_argument("--dt-max", type=float, default=1e6, help="largest time step (default 1e6); "
                   "keep it below 1/growth rate to see an instability grow: implicit steps much "
                   "longer than that damp a growing mode (backward Euler: 1/(1 - sigma dt))")
    p.add_argument("--rtol", type=float, help=f"local error tolerance (default {RTOL:g})")
    p.add_argument("--steady-tol", type=float, default=1e-9, help="steady when RMS |dX/dt~| "
                   "is below this (default 1e-9)")
    p.add_argument("--tol", type=float, help="relative accuracy of mdot*(t~) over the run "
                   "(max error / max mdot*): the cells (doubled from 25 until two meshes agree) "
                   "and --rtol are chosen, instead of given, and the JSON reports "
                   "error_estimate (space and time parts)")
    p.set_defaults(cells=None)         # given or not: --tol chooses them
    p.add_argument("--feed", type=float, help="fed chute (docs/model.md §5c) with this mdot_feed*")
    p.add_argument("--relax", type=float, help="with --feed: relaxation length L~ of the fed "
                   "chute (default 10)")
    p.add_argument("--xdmf", help="XDMF time series of the profiles (nu, u, T on y~)")
    p.add_argument("--every", type=int, default=10, help="write profiles every k steps (10)")
    p.add_argument("--spacetime", metavar="FILE", help="the profiles of every --every steps as "
                   "one mesh over (t~, y~), written by meshio (format from the extension: "
                   ".vtu, .xdmf, .vtk, ...)")
    p.add_argument("--csv", help="CSV time series (%s)" % ",".join(SERIES_COLUMNS))
    p.add_argument("--checkpoint", help="checkpoint .npz, written every --checkpoint-every "
                   "steps and at the end; continue with --from FILE.npz")
    p.add_argument("--checkpoint-every", type=int, default=50, help="(default 50)")
    p.add_argument("--normal-inertia", action="store_true", help="the full normal momentum "
                   "(docs/model.md §5b, normal velocity v~) instead of the quasi-static 5a")

    p = _subcommand(sub, cmd_stability, "stability", "linear stability of a steady state",
                    "Rightmost eigenvalues sigma of J x = -sigma M x (J = dF/dw, M = dF/dw_dot "
                    "of the same residual) at the steady state, by SLEPc shift-invert; growth "
                    "rates in units sqrt(g cos theta/d). Closed chute (fixed H) by default, "
                    "the fed chute of docs/model.md §5c with --relax.", mesh=True)
    grp = p.add_argument_group("target (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H")
    p.add_argument("--near-mdot", type=float, help="the steady state nearest this mdot*")
    p.add_argument("--relax", type=float, help="fed chute with relaxation length L~")
    p.add_argument("--nev", type=int, default=6, help="eigenvalues to report (default 6)")
    p.add_argument("--normal-inertia", action="store_true", help="the full normal momentum "
                   "(docs/model.md §5b): adds the normal (compaction) modes")

    from . import atlas
    atlas.add_arguments(_subcommand(
        sub, lambda a: atlas.command(a, _params(a)), "atlas", "regime atlas: fold and extremum "
        "curves in two parameters", "Curves of the folds in h/d, the mdot* extrema and the "
        "hold-up extrema of the steady branch over a second parameter (--over), their cusps and "
        "ends; CSVs and a regime map in OUT. With --sweep, one atlas per value of a third "
        "parameter, distributed over MPI ranks (mpiexec -n N granflow atlas ...).", mesh=True))
    return parser


def _negative_values(argv: list[str]) -> list[str]:
    """Join "--opt -1e-9" into "--opt=-1e-9": argparse takes a negative number in scientific
    notation for an option."""
    out: list[str] = []
    for tok in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and tok.startswith("-"):
            try:
                float(tok)
            except ValueError:
                pass
            else:
                out[-1] += "=" + tok
                continue
        out.append(tok)
    return out


JIT_STALE_S = 300.0   # an FFCx compile lock older than this was left by a killed run


def _petsc_options(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split the solvers' PETSc options ("-granflow_closed_snes_max_it 2": one dash, a solver
    prefix granflow_...) with their values from the other arguments.  A value is the next token
    unless that starts with a dash (a negative number is a value).  Global options (-log_view)
    go in PETSC_OPTIONS."""
    def is_value(tok: str) -> bool:
        try:
            return float(tok) is not None
        except ValueError:
            return not tok.startswith("-")

    rest, petsc, i = [], [], 0
    while i < len(argv):
        if argv[i].startswith("-granflow_"):
            takes_value = i + 1 < len(argv) and is_value(argv[i + 1])
            petsc += argv[i:i + 1 + takes_value]
            i += 1 + takes_value
        else:
            rest.append(argv[i])
            i += 1
    return rest, petsc


# subcommands that use all MPI ranks; every other one is a single serial run
PARALLEL_COMMANDS = ("atlas",)


def _start(argv: list[str]) -> argparse.Namespace:
    """Start-up: parse the arguments; start PETSc (on rank 0 alone for a single run under
    mpiexec, with the user's solver options, without PETSc's own signal handlers) and, for a
    finite-element subcommand, import DOLFINx and the model; from then on signals end the run
    cleanly.  ``args.serial`` is set when the other ranks only wait."""
    global _READY
    _READY = False
    for s in _STOP:
        signal.signal(s, _on_signal)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)     # a closed pipe: BrokenPipeError
    argv, petsc = _petsc_options(argv)
    args = build_parser().parse_args(_negative_values(argv))
    load_solver_stack()
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    args.serial = comm.size > 1 and args.command not in PARALLEL_COMMANDS
    if not (args.serial and comm.rank > 0):
        import petsc4py
        petsc4py.init(["granflow", "-no_signal_handler"],     # no-op once imported
                      comm=MPI.COMM_SELF if args.serial else None)
        from petsc4py import PETSc
        if petsc:
            PETSc.Options().insertString(" ".join(petsc))
        if args.jit:      # the compiled modules the subcommand needs, imported while a
            # signal still ends the start-up (steady needs dynamics only to release a layer)
            from ..chute import steady  # noqa: F401  (compiled while a signal ends the start-up)
            if getattr(args, "xdmf", None):
                load_h5py()
    _READY = True
    return args


def _serial_run(args: argparse.Namespace) -> int:
    """The subcommand; under mpiexec a single-run subcommand runs on rank 0 only (one JSON
    document, one writer of each file) and the other ranks wait, without spinning, for its
    exit status."""
    if not args.serial:
        return _run(args)
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    if comm.rank > 0:
        request = comm.irecv(source=0)
        while not (reply := request.test())[0]:
            time.sleep(0.05)
        return reply[1]
    print(f"granflow {args.command}: a single run is serial: rank 0 of {comm.size} runs it and "
          "the other ranks wait (a parallel sweep: granflow atlas)", file=sys.stderr)
    status = EXIT_FAILED
    try:
        status = _run(args)
        return status
    except ValueError:                    # bad input (reported by main)
        status = EXIT_INPUT
        raise
    finally:                              # the waiting ranks exit with rank 0's status
        for rank in range(1, comm.size):
            comm.send(status, dest=rank)


def _clear_stale_jit_locks() -> None:
    """Remove FFCx compile locks older than JIT_STALE_S from the JIT cache.

    FFCx marks a compile in progress by an empty <module>.c file and its end by
    <module>.c.cached; a run killed in between leaves the lock, and every later run that needs
    the module waits for it and fails with a TimeoutError."""
    from dolfinx.jit import get_options

    now = time.time()
    for lock in Path(get_options()["cache_dir"]).glob("*.c"):
        with contextlib.suppress(OSError):
            if (not lock.with_suffix(".c.cached").exists()
                    and now - lock.stat().st_mtime > JIT_STALE_S):
                lock.unlink()


def _run(args: argparse.Namespace) -> int:
    """The subcommand; a form whose compile lock is held (a compile interrupted less than
    JIT_STALE_S ago, or still running in another process) is compiled in a private cache."""
    _common_checks(args)
    if not args.jit:
        return args.func(args)
    from dolfinx import jit

    _clear_stale_jit_locks()
    try:
        return args.func(args)
    except TimeoutError as err:
        if "JIT compilation timed out" not in str(err):
            raise
    cache = jit.get_options()["cache_dir"]
    print(f"granflow {args.command}: the JIT cache {cache} holds the lock of an interrupted "
          "(or running) compile; compiling in a private cache for this run", file=sys.stderr)
    default = jit.DOLFINX_DEFAULT_JIT_OPTIONS["cache_dir"]
    with tempfile.TemporaryDirectory(prefix="granflow-jit-") as private:
        jit.DOLFINX_DEFAULT_JIT_OPTIONS["cache_dir"] = (Path(private), default[1])
        try:
            return args.func(args)
        finally:
            jit.DOLFINX_DEFAULT_JIT_OPTIONS["cache_dir"] = default


def _quiet_broken_pipe() -> int:
    """stdout was closed by its reader (``| head``): stop without a word."""
    with contextlib.suppress(OSError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return EXIT_PIPE


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; the exit status is 0 done, 1 failed (the reason on stderr),
    2 bad input (the option or file named), 130 interrupted (what was kept on stderr), 141
    stdout closed by its reader.

    As the ``granflow`` command (no ``argv``) the process then ends at once: every output is
    closed and synced, and the interpreter's shutdown (MPI/PETSc finalization, where a signal
    would kill it or print a traceback) has nothing left to do."""
    if argv is not None:
        return _main(argv)
    status = _main(sys.argv[1:])
    from mpi4py import MPI
    if MPI.COMM_WORLD.size > 1:      # under mpiexec MPI must finalize
        return status
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        status = _quiet_broken_pipe()
    sys.stderr.flush()
    os._exit(status)


def _main(argv: list[str]) -> int:
    global _READY
    previous = {s: signal.getsignal(s) for s in _STOP}
    command = argv[0] if argv else ""
    _SIGNALS.clear()
    try:
        args = _start(list(argv))
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)   # non-finite results are refused
            try:
                return _serial_run(args)
            except BrokenPipeError:
                return _quiet_broken_pipe()
            except Failed as err:
                if args.json and err.result is not None:
                    emit(err.result, True)
                print(f"granflow {args.command}: {err} {_where(args)}", file=sys.stderr)
                return EXIT_FAILED
            except ValueError as err:  # ParameterError, and validation in solvers/analytic
                if _SIGNALS:
                    raise KeyboardInterrupt from err
                print(f"granflow {args.command}: error: {err}", file=sys.stderr)
                return EXIT_INPUT
            except MemoryError:
                print(f"granflow {args.command}: out of memory; use fewer --cells",
                      file=sys.stderr)
                return EXIT_FAILED
            except Exception as err:       # a PETSc failure that the solvers did not meet
                if _SIGNALS or not type(err).__module__.startswith("petsc4py"):
                    raise
                print(f"granflow {args.command}: the PETSc solve failed ({err}) {_where(args)}",
                      file=sys.stderr)
                return EXIT_FAILED
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except BaseException as err:
        if not _interrupted(err):
            raise
        print(f"\ngranflow {command}: interrupted before a result; nothing was written",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        _READY = False
        for s, handler in previous.items():
            signal.signal(s, handler)


if __name__ == "__main__":
    sys.exit(main())
