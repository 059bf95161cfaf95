"""``granflow branch``: the steady branch by arclength continuation in depth, hold-up or a
physical parameter, written to a CSV as it is traced, checkpointed for --resume, and with --tol
on a mesh chosen for the accuracy of what it reports."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..core.errors import ParameterError
from ..core.files import load_npz
from ..core.parameters import (BRANCH_COLUMNS, CONTINUATION, Parameters, metadata_changes,
                               to_cgs)
from .options import (EXIT_DONE, EXIT_FAILED, EXIT_INCOMPLETE, EXIT_INTERRUPTED, MAX_DEPTH,
                      _SIGNALS, Output,
                      _check, _closures, _params, _positive, _subcommand, _where, writing)


def add_arguments(sub: argparse._SubParsersAction) -> None:
    """The branch subcommand's parser."""
    p = _subcommand(sub, run, "branch", "steady branch by arclength continuation in "
                    "depth or a parameter", "The steady branch from --from to --to through its "
                    "folds, in depth h/d (default: from h/d = FROM upward until h/d leaves "
                    "[FROM, TO]), hold-up or a physical parameter at fixed depth or hold-up; each "
                    "point is written to the CSV as it is found; OUT.state.npz is checkpointed "
                    "every 2 s and at every stop (an interrupted run keeps the points, and "
                    "--resume continues it).", mesh=True)
    p.add_argument("--parameter", default="depth",
                   choices=list(CONTINUATION),
                   help="continuation parameter (default depth); in the units of its option "
                   "(angles in degrees, Fr in those of --units); a physical parameter "
                   "overrides its option (e.g. --theta) along the branch")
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


def _branch_setup(args: argparse.Namespace) -> tuple[dict, dict]:
    """Check the branch arguments; the keyword arguments of SteadyStates.branch and the run's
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
        field = CONTINUATION[args.parameter].field      # given in the units of --units
        args.lower, args.upper = (to_cgs(field, v, args.units) for v in (args.lower, args.upper))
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
    defining = {k: v for k, v in vars(args).items() if not k.startswith("_")
                if k not in ("func", "command", "out", "json", "resume", "max_points")}
    return kw, defining


def _branch_resume(state: str, defining: dict, params: Parameters, degree: int,
                   closures: dict):
    """The checkpoint point and meta of --resume, checked against this run's physics and
    numerics (:func:`granflow_fem.chute.metadata.run_metadata` of the checkpoint's mesh) and
    then its arguments; ``closures``: the metadata of this run's closure set."""
    from ..chute.branch import BRANCH_STATE_KEYS
    from ..chute.metadata import numerics_metadata, physics_metadata
    from ..discretize.model import Discretization
    from ..solvers.continuation import load_checkpoint

    _check(Path(state).is_file(), f"--resume: no checkpoint {state} (from an earlier run with "
           f"--out {state.removesuffix('.state.npz')})")
    data = load_npz(state, BRANCH_STATE_KEYS, "--resume")
    _check(np.all(np.isfinite(data["X"])) and np.all(np.isfinite(data["tangent"])),
           f"--resume {state}: the checkpoint state is not finite")
    try:
        resume, meta = load_checkpoint(state)
        meta["args"], meta["points"], meta["events"], meta["history"]
        ran = meta["metadata"]
        run = dict(physics_metadata(params, closures),
                   **numerics_metadata(Discretization(cells=meta["cells"], degree=degree)))
    except (ValueError, KeyError, TypeError):
        raise ParameterError(f"--resume {state}: not a checkpoint of this granflow version"
                             ) from None
    changes = metadata_changes(ran, json.loads(json.dumps(run)))
    if changes:
        raise ParameterError(f"--resume {state}: a checkpoint of other physics or numerics "
                             f"than this run (checkpoint -> run): {', '.join(changes)}")
    old = json.loads(json.dumps(defining))
    if meta["args"] != old:
        diff = ", ".join(f"{k} {meta['args'].get(k)!r} -> {old.get(k)!r}"
                         for k in sorted(set(meta["args"]) | set(old))
                         if meta["args"].get(k) != old.get(k))
        raise ParameterError(f"--resume with other arguments than the run in {state}: {diff}")
    return resume, meta


def run(args: argparse.Namespace) -> int:
    """Trace the branch (:func:`granflow_fem.chute.branch.run_branch`), each point written to
    --out as it is found, and report its folds, extrema and end (the CSV and its checkpoint
    checked first: :func:`.options.writing`)."""
    kw, defining = _branch_setup(args)
    state = args.out + ".state.npz"        # checkpoint: the last point, for --resume
    with writing([Output("--out", args.out, (("its checkpoint", Path(state)),))]):
        return _trace(args, kw, defining, state)


def _trace(args: argparse.Namespace, kw: dict, defining: dict, state: str) -> int:
    """The run of :func:`run` (its outputs checked and held)."""
    from ..chute.branch import run_branch
    from ..io.console import Progress, clean, emit, results
    from ..io.tables import CsvSeries

    params = _params(args)
    label = args.parameter
    columns = tuple(dict.fromkeys((label,) + BRANCH_COLUMNS)) \
        + (("growth_rate", "stable") if args.stability else ()) + ("newton_iterations",)
    fold_keys = tuple(dict.fromkeys((label, "depth", "mdot", "holdup")))
    where_keys = tuple(dict.fromkeys((label, "depth")))
    resume = None
    if args.resume:
        resume = _branch_resume(state, defining, params, args.degree,
                                _closures(args).metadata())
        summary = resume[1]["summary"]
        if summary is not None:                # that run had finished: nothing to add
            emit(dict(summary, wall_time_s=0.0), args.json)
            return EXIT_DONE if summary["completed"] else EXIT_FAILED
    progress = Progress()
    t0 = time.perf_counter()
    tables: list[CsvSeries] = []           # the CSV of the pass under way
    last: dict = {}                        # the values of the last point written

    def on_pass(cells: int, keep: int | None) -> None:
        while tables:
            tables.pop().close()
        tables.append(CsvSeries(args.out, columns, keep=keep, option="--out"))

    def on_point(values: dict, record, cells: int) -> None:
        tables[-1].write(values)
        last.update(values)
        progress.update(f"branch: {record.points} points on {cells} cells, {label} "
                        f"= {values[label]:.6g}, h/d = {values['depth']:.4f}, mdot* = "
                        f"{values['mdot']:.4f}, folds {len(record.of_kind('fold'))}, "
                        f"{time.perf_counter() - t0:.1f} s")

    def on_check(cells: int) -> None:
        progress.update(f"branch: checking {cells} cells against {2 * cells}")

    try:
        result = run_branch(params, args.lower, args.upper, **kw, cells=args.cells,
                            degree=args.degree, tol=args.tol, stability=args.stability,
                            relax=args.relax, max_points=args.max_points, checkpoint=state,
                            resume=resume, args=defining, on_pass=on_pass, on_point=on_point,
                            on_check=on_check, signalled=lambda: bool(_SIGNALS),
                            closures=_closures(args))
    finally:
        for table in tables:
            table.close()
    record = result.record
    status = EXIT_INTERRUPTED if result.interrupted else EXIT_FAILED if result.failed \
        else EXIT_DONE if result.completed else EXIT_INCOMPLETE
    resumable = f" (--resume continues from {state})" if Path(state).is_file() else ""
    if result.error is not None:
        print(f"\ngranflow branch: stopped early: {result.reason} {_where(args)}; "
              f"{record.points} points kept in {args.out}{resumable}", file=sys.stderr)
    elif status == EXIT_INCOMPLETE:        # --max-points: not the branch asked for
        print(f"granflow branch: stopped after {record.points} points (--max-points) at "
              f"{label} = {last[label]:.6g}, before --to {args.upper:g}; {record.points} points "
              f"kept in {args.out}{resumable}", file=sys.stderr)
    progress.done()
    reason = result.reason or record.end
    estimate = result.estimate
    summary = {"points": record.points, "folds": record.folds(fold_keys),
               "mdot_extrema": record.extrema(where_keys + ("mdot",)), "out": args.out,
               "parameter": label, "completed": result.completed, "friction": args.friction,
               "closures": _closures(args).metadata(),
               "cells": result.cells, "degree": args.degree, "tol": args.tol,
               "error_estimate": estimate, "wall_time_s": time.perf_counter() - t0}
    for e in record.of_kind("asymptote"):
        summary["asymptote"] = {k: e["extrapolated"][k] for k in where_keys + ("holdup",)}
    if reason:
        summary["reason"] = reason
    if result.completed:                   # a --resume of a finished run only reports
        result.save(clean(summary))
    if args.json:
        emit(summary, True)
    else:
        print(f"{record.points} points written to {args.out} ({result.cells} cells"
              + (f", error estimate {estimate:.2g}" if estimate is not None else "")
              + f"); folds at {label} = {[round(f[label], 6) for f in summary['folds']]}; "
              f"mdot* extrema {[(e['kind'], round(e['mdot'], 6)) for e in summary['mdot_extrema']]}"
              + (f"; {reason}" if reason else ""), file=results())
    return status
