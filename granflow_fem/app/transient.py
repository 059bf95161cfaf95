"""``granflow transient``: time stepping of the transient equations from rest, a steady state,
a checkpoint or a profile table, with CSV, XDMF, space-time and checkpoint outputs (with --tol
on the cells and local error tolerance chosen for the accuracy)."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..core.errors import ConvergenceError, NoSteadyState, ParameterError, ToleranceNotMet
from ..core.files import load_npz
from ..core.signals import deferred_interrupt
from ..io.console import Progress, emit
from ..io.tables import CheckpointExport, CsvSeries, read_csv_columns
from ..io.xdmf import ProfileSeries
from .options import (CELLS, EXIT_DONE, EXIT_FAILED, EXIT_INTERRUPTED, MAX_DEPTH, MAX_STEPS,
                      RTOL, _SIGNALS, Failed, Input, Output, _check, _closures, _interrupted,
                      _params, _positive, _subcommand, _where, writing)

SERIES_COLUMNS = ("t", "dt", "depth", "holdup", "mdot", "T_base", "kinetic", "thermal",
                  "mass_error", "rate", "newton_iterations")
CHECKPOINT_KEYS = ("times", "states", "dt_next", "fed", "H", "feed", "relax", "steps",
                   "metadata")
PROFILE_COLUMNS = ("xi", "nu", "u", "T")
RTOL_MAX = 0.1          # --rtol: the loosest local error tolerance that controls the error
STEADY_TOL_MAX = 1e-3   # --steady-tol: RMS |dX/dt~| of a state that may be called steady


def add_arguments(sub: argparse._SubParsersAction) -> None:
    """The transient subcommand's parser."""
    p = _subcommand(sub, run, "transient", "time stepping of the transient equations",
                    "Integrate the equations of docs/model.md §5a in time from an initial "
                    "state, implicitly (adaptive BE/BDF2 or PETSc TS), to a final time or until "
                    "steady (RMS of dX/dt~ below --steady-tol). Time t~ in units "
                    "sqrt(d/(g cos theta)).", mesh=True)
    p.add_argument("--holdup", type=float, help="hold-up H (closed chute: fixed; fed: initial)")
    p.add_argument("--from", dest="start", default="rest", help="initial state: rest, steady "
                   "(the steady state at --holdup), a checkpoint .npz, or a profile .csv with "
                   "columns xi,nu,u,T (default rest)")
    p.add_argument("--near-mdot", type=float,
                   help="with --from steady: the state nearest this mdot*")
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


def _outputs(args: argparse.Namespace) -> tuple[list[Output], list[Input]]:
    """The outputs of the run with the files their formats add, and its --from file."""
    from ..io.spacetime import check_format, spacetime_files
    from ..io.xdmf import series_files

    outputs = [Output(o, p) for o, p in (("--csv", args.csv), ("--checkpoint", args.checkpoint))
               if p]
    if args.xdmf:
        _check(not Path(args.xdmf).is_dir(), f"--xdmf {args.xdmf!r}: is a directory, give a "
               "file name")
        xdmf, h5 = series_files(args.xdmf)
        outputs.append(Output("--xdmf", xdmf, (("its HDF5 file", h5),)))
    if args.spacetime:
        try:
            check_format(args.spacetime)
        except ValueError as err:
            raise ParameterError(f"--spacetime: {err}") from None
        *companions, mesh = spacetime_files(args.spacetime)
        outputs.append(Output("--spacetime", mesh, tuple(("its HDF5 file", c)
                                                          for c in companions)))
    inputs = [Input("--from", args.start, ("--checkpoint",))] \
        if args.start not in ("rest", "steady") else []
    return outputs, inputs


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
    from ..chute.steady import SteadyStates

    source, m = args.start, flow.model
    if source.endswith(".npz"):
        try:
            flow.load(source)
        except ValueError as err:       # other physics or numerics: what differs
            raise ParameterError(f"--from {err}") from None
        return f"checkpoint {source} at t~ = {flow.integrator.t:g}"
    if source == "rest":
        flow.rest(args.holdup)
    elif source == "steady":
        chute = SteadyStates(m.params, m.disc, closures=m.closures)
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
    from ..chute.refine import RTOL_MIN

    _check(args.rtol is None or RTOL_MIN <= args.rtol <= RTOL_MAX,
           f"rtol = {args.rtol} must be between {RTOL_MIN:g} (tighter meets the Newton "
           f"solves' round-off) and {RTOL_MAX:g} (looser is no error control)")
    _check(args.steady_tol <= STEADY_TOL_MAX, f"steady-tol = {args.steady_tol:g} is above "
           f"{STEADY_TOL_MAX:g}: a layer still changing that fast is not steady")
    dt_min = StepPolicy.dt_min
    _check(args.dt >= dt_min, f"dt = {args.dt:g} is below the smallest step {dt_min:g}")
    _check(args.dt <= args.dt_max, f"dt = {args.dt:g} is above dt-max = {args.dt_max:g}")
    _check(args.t_final is None or args.t_final <= MAX_STEPS * args.dt_max,
           f"t-final = {args.t_final} needs more than {MAX_STEPS} steps of dt-max = "
           f"{args.dt_max:g}")
    _check(math.isfinite(args.perturb) and args.perturb >= 0,
           f"perturb = {args.perturb} must be finite and at least 0")
    _check(args.seed >= 0, f"seed = {args.seed} must be at least 0 (the seed of --perturb)")
    _check(args.every >= 1, f"every = {args.every} must be at least 1")
    _check(args.checkpoint_every >= 1,
           f"checkpoint-every = {args.checkpoint_every} must be at least 1")
    _check(args.feed is None or (math.isfinite(args.feed) and 0 <= args.feed <= MAX_DEPTH),
           f"feed = {args.feed} must be between 0 and {MAX_DEPTH:g}")
    _check(args.relax is None or args.feed is not None,
           "--relax is the relaxation length of the fed chute; give --feed too")
    _check(args.near_mdot is None or args.start == "steady",
           "--near-mdot picks the state of --from steady")


def _transient_ok(args: argparse.Namespace, res, t: float) -> bool:
    """Done: steady when --until-steady asked for it, else --t-final reached."""
    if res is None:
        return False
    if args.until_steady:
        return res.steady
    return t >= args.t_final * (1 - 1e-12)


def _transient_accuracy(args: argparse.Namespace, start):
    """The cells and rtol of a --tol run (chute.refine.run_to_tolerance); Failed when not met."""
    from ..chute.refine import run_to_tolerance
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


def run(args: argparse.Namespace) -> int:
    """Integrate from the initial state and print the run's summary; the series go to the
    files asked for (every option and output checked first: :func:`.options.writing`)."""
    _transient_checks(args)
    outputs, inputs = _outputs(args)
    data = _read_start(args)
    with writing(outputs, inputs), contextlib.ExitStack() as opened:
        return _integrate(args, data, opened)


def _integrate(args: argparse.Namespace, data: dict | None, opened: contextlib.ExitStack
               ) -> int:
    """The run of :func:`run`; the series it writes are entered in ``opened`` (an output that
    cannot be opened drops those opened before it, unwritten)."""
    from ..chute.transient import Transient
    from ..discretize.model import ChuteModel, Discretization
    from ..io.spacetime import write_spacetime
    from ..solvers.timestep import StepPolicy

    fed = args.feed is not None

    def start_on(cells: int) -> tuple[Transient, str]:
        model = ChuteModel(_params(args), Discretization(cells=cells, degree=args.degree),
                           normal_inertia=args.normal_inertia, closures=_closures(args))
        flow = Transient(model, fed=fed)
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
    table = opened.enter_context(CsvSeries(args.csv, SERIES_COLUMNS, keep=None if upto is None
                                           else (lambda row: row["t"] <= upto))) \
        if args.csv else None
    # the profiles go to --xdmf every --every steps counted from the run's start (a resumed
    # run continues the count of its checkpoint: its frames fall at the uninterrupted run's)
    # and at its end; a resume drops the end frame of the run it continues
    on_grid = flow.steps % args.every == 0
    series = opened.enter_context(ProfileSeries(
        args.xdmf, keep=None if restart is None else restart if on_grid
        else float(np.nextafter(restart, -math.inf)))) if args.xdmf else None
    xdmf = str(series.path) if series else None
    checkpoints = CheckpointExport(args.checkpoint, flow.save, args.checkpoint_every) \
        if args.checkpoint else None
    frames = [] if args.spacetime else None
    progress = Progress()
    begin = flow.observe()
    steps, peak = 0, begin["mdot"]      # peak: the largest mdot* of the run

    def write_profiles(t: float, to_series: bool = True) -> None:
        """The profiles at t~ = t, once: a time already written (the step an interrupt
        followed, the checkpoint's time) is not written again."""
        with deferred_interrupt():     # a step of the series is written whole
            if series and to_series and not (series.keys and series.keys[-1] == t):
                obs = flow.observe()
                series.write(t, dict(model.profiles(), t=t, depth=obs["depth"],
                                     mdot=obs["mdot"], holdup=obs["holdup"]))
            if frames is not None and not (frames and frames[-1][0] == t):
                frames.append((t, model.profiles()))

    def on_step(rec) -> None:
        nonlocal steps, peak
        steps += 1
        obs = flow.observe()
        peak = max(peak, obs["mdot"])
        with deferred_interrupt():     # the step's row, profiles and checkpoint, all or none
            if table:
                table.write(dict(obs, t=rec.t, dt=rec.dt, rate=rec.rate,
                                 newton_iterations=rec.newton_its))
            if flow.steps % args.every == 0:
                write_profiles(rec.t)
            if checkpoints:
                checkpoints.step(flow.steps)
        progress.update(f"transient: step {steps}, t~ = {rec.t:.4g}, dt = {rec.dt:.3g}, "
                        f"h/d = {obs['depth']:.4f}, mdot* = {obs['mdot']:.4f}, "
                        f"rate {rec.rate:.2e}")

    res, status = None, EXIT_DONE
    try:
        t_start = flow.integrator.t
        write_profiles(t_start, on_grid)
        res = flow.run(args.scheme, t_final=args.t_final or math.inf,
                       until_steady=args.until_steady, steady_tol=args.steady_tol,
                       policy=policy, on_step=on_step, max_steps=MAX_STEPS)
        reason = res.reason
        if _SIGNALS:       # a signal arrived: interrupted, whatever the solver made of it
            res, reason, status = None, "interrupted", EXIT_INTERRUPTED
    except BaseException as err:
        if not _interrupted(err):
            raise
        reason, status = "interrupted", EXIT_INTERRUPTED
    finally:
        progress.done()
    spacetime = None
    try:
        with deferred_interrupt():     # the outputs are closed whole, also when interrupted
            if checkpoints:
                checkpoints.close()
            if (series or frames is not None) and (res is None or flow.steps % args.every) \
                    and steps:
                write_profiles(flow.integrator.t)
            if frames is not None and len({t for t, _ in frames}) > 1:   # no step: no mesh
                spacetime = args.spacetime
                write_spacetime(spacetime, frames)
            for export in (table, series):
                if export:
                    export.close()
    except KeyboardInterrupt:
        reason, status = "interrupted", EXIT_INTERRUPTED
    try:
        return _report(args, flow, res, reason, status, steps, peak, begin["depth"], dict(
            start=start, fed=fed, accuracy=accuracy, t0=t0, spacetime=spacetime, xdmf=xdmf))
    except KeyboardInterrupt:        # during the summary: the outputs are closed, whole
        print(f"\ngranflow transient: interrupted in its summary at t~ = "
              f"{flow.integrator.t:.6g} after {steps} steps; kept "
              f"{_kept(args, xdmf, spacetime)}", file=sys.stderr)
        return EXIT_INTERRUPTED


def _kept(args: argparse.Namespace, xdmf: str | None, spacetime: str | None) -> str:
    """The outputs on disk once a run's outputs are closed ("nothing" without any)."""
    return ", ".join(p for p in (args.csv, xdmf, args.checkpoint, spacetime) if p) or "nothing"


def _report(args: argparse.Namespace, flow, res, reason: str, status: int, steps: int,
            peak: float, start_depth: float, run: dict) -> int:
    """The summary of a run of :func:`_integrate` (its outputs closed): JSON or text on stdout,
    on stderr what failed or was kept; returns the exit status.  ``run``: start, fed,
    accuracy (of --tol), t0 (its start), the spacetime and xdmf files written."""
    accuracy, spacetime = run["accuracy"], run["spacetime"]
    obs = flow.observe()
    out = dict(t_final=flow.integrator.t, steps=res.steps if res else steps,
               rejected_steps=res.rejected_steps if res else None, depth=obs["depth"],
               holdup=obs["holdup"], mdot=obs["mdot"], T_base=obs["T_base"],
               steady=bool(res and res.steady), mass_error=obs["mass_error"],
               steady_residual=flow.steady_residual(), reason=reason, scheme=args.scheme,
               start=run["start"], fed=run["fed"], friction=args.friction,
               closures=flow.model.closures.metadata(), cells=args.cells,
               degree=args.degree, rtol=args.rtol, tol=args.tol,
               error_estimate=accuracy.estimate if accuracy else None,
               error_estimate_space=accuracy.space if accuracy else None,
               error_estimate_time=accuracy.time if accuracy else None,
               wall_time_s=time.perf_counter() - run["t0"], xdmf=run["xdmf"], csv=args.csv,
               checkpoint=args.checkpoint, spacetime=spacetime)
    if status == EXIT_INTERRUPTED:
        print(f"\ngranflow transient: interrupted at t~ = {out['t_final']:.6g} after {steps} "
              f"steps; kept {_kept(args, run['xdmf'], spacetime)}", file=sys.stderr)
    elif not all(math.isfinite(obs[k]) for k in ("depth", "mdot", "T_base")):
        status = EXIT_FAILED
        print(f"granflow transient: the state is not finite ({reason}) {_where(args)}",
              file=sys.stderr)
    elif not _transient_ok(args, res, out["t_final"]):
        status = EXIT_FAILED
        what = "not steady" if args.until_steady else \
            f"stopped at t~ = {out['t_final']:.6g} before --t-final {args.t_final:g}"
        print(f"granflow transient: {what}: {reason}; the layer "
              f"{flow.fate(peak, reason, start_depth)} {_where(args)}", file=sys.stderr)
    emit(out, args.json)
    return status

