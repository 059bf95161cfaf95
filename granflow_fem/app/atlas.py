"""``granflow atlas``: the regime atlas of one chute configuration (fold and extremum curves
over a second parameter, their cusps and ends), or with --sweep one atlas per value of a third
parameter, distributed over MPI ranks.

The parser is built before PETSc starts (on which communicator depends on the subcommand), so
this module imports nothing of the solver stack: :func:`command` and the functions it calls
import the atlas, the chute and the discretization when they run.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..chute.metadata import numerics_metadata, physics_metadata
from ..chute.regimes import KINDS, OVER
from ..chute.sweep import CostlyEndFirst, distribute, parse_sweep, task_name
from ..core.errors import ConvergenceError, ParameterError
from ..core.parameters import CONTINUATION, Parameters, metadata_changes
from ..io.atlas import (ATLAS_FILES, FIG7_THETA, SWEEP_FILES, TABLE3_DEPTH, regime_map,
                        sweep_plot, write_atlas, write_json, write_rows)
from ..io.console import Progress, results
from .options import Output, _closures, writing

TRACE_CELLS = 20         # --trace-cells: the mesh the curves are traced on (see add_arguments)

if TYPE_CHECKING:
    import numpy as np

    from ..chute.atlas import Atlas
    from ..chute.steady import SteadyStates
    from ..discretize.model import Discretization


def add_arguments(p) -> None:
    """The options of ``granflow atlas`` (the parameter and mesh options come from the CLI)."""
    p.add_argument("--over", default="theta", choices=list(OVER),
                   help="the second parameter of the curves (default theta; angles in degrees)")
    p.add_argument("--from", dest="lower", type=float, required=True, help="lower end of --over")
    p.add_argument("--to", dest="upper", type=float, required=True, help="upper end of --over")
    p.add_argument("--depth-min", type=float, default=1.0, help="h/d window: lower end (1)")
    p.add_argument("--depth-max", type=float, default=40.0, help="h/d window: upper end (40)")
    p.add_argument("--seeds", type=int, default=8, help="one-parameter branches from a thin "
                   "layer that seed the curves, spread over the range (default 8)")
    p.add_argument("--kinds", default=",".join(KINDS), help="comma-separated kinds of curves "
                   f"to trace (default all: {','.join(KINDS)})")
    p.add_argument("--sections", help="comma-separated values of --over at which every "
                   "curve is solved exactly (the sections of the JSON; default 15 for theta "
                   "when the range holds it, the Fig 7 inclination)")
    p.add_argument("--trace-cells", type=int, default=TRACE_CELLS, metavar="N",
                   help="trace the curves, seed them and check the cusps on N cells, and "
                   "solve every cusp, section and curve end again on --cells (default "
                   f"{TRACE_CELLS}; used where N is at most a quarter of --cells; 0: all on "
                   "--cells)")
    p.add_argument("--out", default="atlas", help="output folder (default atlas/)")
    p.add_argument("--fit", action="store_true", help="trace curves whose states have locked "
                   "parts on meshes with vertices on their yield surfaces (smooth curves)")
    p.add_argument("--mesh-check", type=int, metavar="CELLS", help="locate every cusp again "
                   "on CELLS and 2 CELLS cells, with vertices on the yield surfaces of the "
                   "locked parts, and report the change (each cusp's mesh_check)")
    p.add_argument("--sweep", help="NAME=FROM:TO:COUNT: one atlas per value of e, e_w, "
                   "specularity, phi, delta or pf (run under mpiexec to use several ranks)")
    p.add_argument("--resume", action="store_true", help="with --sweep: skip the tasks already "
                   "written to OUT/tasks by an interrupted run of the same arguments")


def _atlas(params: Parameters, disc: Discretization, args) -> Atlas:
    from ..chute.atlas import Atlas

    return Atlas(params, disc, args.over, args.lower, args.upper,
                 (args.depth_min, args.depth_max), args.seeds, tuple(args.kinds.split(",")),
                 fit=args.fit, closures=_closures(args),
                 trace_cells=args.trace_cells if 0 < 4 * args.trace_cells <= args.cells
                 else None)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during the mesh check of an atlas: ``result`` holds the verified atlas and the
    checks finished so far."""

    def __init__(self, result: dict) -> None:
        super().__init__()
        self.result = result


def _run_atlas(atlas: Atlas, args, report) -> dict:
    """The atlas's result with its sections at the Fig 7 inclination and the run's facts."""
    t0 = time.perf_counter()
    result = atlas.run(report)
    if args.mesh_check:
        try:
            checks = atlas.mesh_check(args.mesh_check, report)
            for cusp, check in zip(result["cusps"], checks):
                cusp["mesh_check"] = check
        except KeyboardInterrupt as err:      # the verified cusps and the checks so far stay
            raise Interrupted(result) from err
    disc = atlas.disc
    sections = [s for value in _section_values(args) for c in atlas.curves
                for s in atlas.section(c, value)]
    result.update(sections=sections, cells=disc.cells, degree=disc.degree,
                  wall_time_s=time.perf_counter() - t0)
    return result


def _section_values(args) -> list[float]:
    """The values of --over of the sections (ValueError for one outside the range)."""
    if args.sections is None:
        return [FIG7_THETA] if args.over == "theta" and args.lower <= FIG7_THETA <= args.upper \
            else []
    try:
        values = [float(v) for v in args.sections.split(",")]
    except ValueError:
        raise ValueError(f"--sections {args.sections!r}: not a list of numbers") from None
    outside = [v for v in values if not args.lower <= v <= args.upper]
    if outside:
        raise ValueError(f"--sections {outside} outside [{args.lower:g}, {args.upper:g}]")
    return values


def command(args, params: Parameters) -> int:
    """``granflow atlas``: one atlas, or with --sweep one per value (over MPI ranks)."""
    from ..discretize.model import Discretization

    line = Progress()

    def progress(message: str) -> None:
        line.update(message) if message else line.done()

    disc = Discretization(cells=args.cells, degree=args.degree)
    if args.lower >= args.upper:
        raise ValueError(f"need --from < --to, got {args.lower} and {args.upper}")
    if args.mesh_check is not None and args.mesh_check < 4:
        raise ValueError(f"--mesh-check {args.mesh_check}: need at least 4 cells")
    if args.resume and not args.sweep:
        raise ValueError("--resume continues a --sweep")
    _section_values(args)
    sweep = _sweep_checks(args, params) if args.sweep else None
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    with contextlib.ExitStack() as held:       # rank 0 checks and holds the folder
        error = None
        if comm.Get_rank() == 0:
            try:
                held.enter_context(writing([Output("--out", args.out, files=SWEEP_FILES
                                                   if sweep else ATLAS_FILES)]))
            except ParameterError as err:
                error = err
        if sweep and comm.bcast(error is not None, root=0) and error is None:
            return 2                            # reported once, by rank 0
        if error is not None:
            raise error
        if sweep:
            return _sweep_command(args, params, disc, *sweep)
        if comm.Get_rank() != 0:                # one atlas is one task: rank 0 solves it
            return 0
        return _one_atlas(args, params, disc, progress)


def _one_atlas(args, params: Parameters, disc: Discretization, progress) -> int:
    """One atlas into --out (rank 0)."""
    t0 = time.perf_counter()
    atlas = _atlas(params, disc, args)
    out = Path(args.out)
    try:
        result = _run_atlas(atlas, args, lambda s: progress(
            f"atlas: {s} ({time.perf_counter() - t0:.0f} s)"))
    except KeyboardInterrupt as err:
        progress("")
        kept = err.result if isinstance(err, Interrupted) else atlas.result()
        write_atlas(kept, out)
        what = "cusps verified, mesh check cut short" if isinstance(err, Interrupted) \
            else "cusps not verified"
        print(f"granflow atlas: interrupted; the {len(atlas.curves)} curves traced so far "
              f"are in {out}/ ({what})", file=sys.stderr)
        return 130
    progress("")
    if args.over == "theta" and args.lower <= FIG7_THETA <= args.upper \
            and args.plane == "smooth" and params.p_f == 1.0:
        result["table3"] = _table3(atlas.fine.chute, params)
    write_atlas(result, out)
    try:
        regime_map(result, out / "regime_map.png", title=f"{args.plane} plane, {args.theory}")
    except KeyboardInterrupt:
        print(f"granflow atlas: interrupted while drawing the regime map; the tables are in "
              f"{out}/", file=sys.stderr)
        return 130
    summary = dict(result, out=str(out))
    if args.json:
        print(json.dumps(summary, indent=1), file=results())
    else:
        where = ", ".join(f"{c['kind']} at {args.over} {c[args.over]:.5f}"
                          for c in result["cusps"])
        print(f"{len(result['curves'])} curves, {len(result['cusps'])} cusps ({where}); "
              f"written to {out}/", file=results())
    if not result["curves"]:
        print(f"granflow atlas: no fold or extremum found on the seed branches in "
              f"{args.over} [{args.lower:g}, {args.upper:g}]", file=sys.stderr)
        return 1
    return 0


def _table3(chute: SteadyStates, params: Parameters) -> dict:
    """The paper's Table 3 point (15 deg, h/d = 9.89), the first state from a thin layer,
    on the atlas's chute (its forms compiled: a chute of its own cost 1.5 s of form
    processing)."""
    chute.params = params.replace(theta=FIG7_THETA)
    v = chute.solve("depth", TABLE3_DEPTH).values
    return {"theta": FIG7_THETA, "depth": v["depth"], "mdot": v["mdot"], "holdup": v["holdup"]}


def _sweep_start(args, out: Path, sweep: dict) -> str | None:
    """Rank 0: OUT/tasks made and OUT/sweep.json written (the arguments, physics and numerics
    of the sweep), or with --resume compared with those of the interrupted run (physics and
    numerics first, as "theta 15.0 -> 16.0"); the refusal, or None."""
    tasks_dir, meta_path = out / "tasks", out / "sweep.json"
    tasks_dir.mkdir(parents=True, exist_ok=True)
    if args.resume:
        if not meta_path.exists():
            return f"--resume: no sweep in {out} (sweep.json missing)"
        old = json.loads(meta_path.read_text())
        if not (isinstance(old, dict) and {"args", "metadata"} <= set(old)):
            return f"--resume: {meta_path} is not a sweep of this granflow version"
        changes = metadata_changes(old["metadata"], sweep["metadata"])
        if changes:
            return (f"--resume: the sweep in {out} has other physics or numerics than this "
                    f"run (sweep -> run): {', '.join(changes)}")
        was, now = old["args"], sweep["args"]
        if was != now:
            diff = ", ".join(f"{k} {was.get(k)!r} -> {now.get(k)!r}"
                             for k in sorted(set(was) | set(now)) if was.get(k) != now.get(k))
            return f"--resume with other arguments than the run in {out}: {diff}"
    else:
        for f in tasks_dir.glob("*.json"):
            f.unlink()
    write_json(meta_path, sweep)
    return None


def _sweep_checks(args, params: Parameters) -> tuple[str, np.ndarray]:
    """The swept parameter and its values, every task's parameters checked up front."""
    from ..chute.atlas import Atlas

    field_name, values = parse_sweep(args.sweep)
    if field_name == CONTINUATION[args.over].field:
        raise ValueError(f"--sweep {args.sweep}: the swept parameter is --over itself")
    for value in values:
        params.replace(**{field_name: float(value)})
    Atlas.check(params, args.over, args.lower, args.upper, (args.depth_min, args.depth_max),
                args.seeds, tuple(args.kinds.split(",")))
    return field_name, values


def _sweep_command(args, params: Parameters, disc: Discretization, field_name: str,
                   values: np.ndarray) -> int:
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    out = Path(args.out)
    tasks_dir = out / "tasks"
    defining = {k: v for k, v in vars(args).items()
                if k not in ("func", "json", "resume", "out") and not k.startswith("_")}
    # the physics (the closure set's too) and numerics of the sweep, as JSON gives them back
    sweep = json.loads(json.dumps({"args": defining, "metadata": dict(
        physics_metadata(params, _closures(args).metadata()),
        **numerics_metadata(disc, normal_inertia=False))}))
    error = None
    if rank == 0:
        try:
            error = _sweep_start(args, out, sweep)
        except OSError as err:      # reported by rank 0, every rank ends
            error = f"--out {out}: {err.strerror or err}"
    error = comm.bcast(error, root=0)
    if error:                                  # reported once, by rank 0
        if rank == 0:
            raise ValueError(error)
        return 2
    names = [task_name(field_name, v) for v in values]
    todo = comm.bcast([i for i, n in enumerate(names) if not (tasks_dir / f"{n}.json").exists()]
                      if rank == 0 else None, root=0)
    t0 = time.perf_counter()

    def run(i: int) -> None:
        start = time.perf_counter()
        record = {"value": float(values[i]), "parameter": field_name, "rank": rank}
        try:
            atlas = _atlas(params.replace(**{field_name: float(values[i])}), disc, args)
            record.update(_run_atlas(atlas, args, lambda s: None), status="done")
        except (ConvergenceError, ValueError) as err:
            record.update(status="failed", reason=str(err))
        record["task_time_s"] = time.perf_counter() - start
        write_json(tasks_dir / f"{names[i]}.json", record)
        done = sum(1 for _ in tasks_dir.glob("*.json"))
        print(f"granflow atlas: {names[i]} {record['status']} on rank {rank} in "
              f"{record['task_time_s']:.1f} s ({done}/{len(names)} tasks written, "
              f"{time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    try:
        distribute(CostlyEndFirst(todo), run, comm)
    except KeyboardInterrupt:
        kept = sum(1 for _ in tasks_dir.glob("*.json"))
        print(f"granflow atlas: interrupted on rank {rank}; {kept} of {len(names)} tasks kept "
              f"in {tasks_dir} (--resume continues)", file=sys.stderr)
        return 130
    if rank != 0:
        return 0
    records = [json.loads((tasks_dir / f"{n}.json").read_text()) for n in names]
    table = [dict(c, **{field_name: r["value"]}) for r in records if r["status"] == "done"
             for c in r["cusps"]]
    over = args.over
    keys = (field_name, "kind", over, "depth", "mdot", "holdup")
    # the swept value as its task name gives it (every digit that tells the values apart)
    write_rows(out / "sweep_cusps.csv", keys, [[repr(c[field_name])] + [c[k] for k in keys[1:]]
                                              for c in table])
    sweep_plot(table, field_name, over, out / "sweep_cusps.png")
    summary = {"sweep": {"parameter": field_name, "values": values.tolist()},
               "ranks": size, "wall_time_s": time.perf_counter() - t0,
               "tasks": [{"value": r["value"], "status": r["status"], "rank": r["rank"],
                          "task_time_s": r["task_time_s"], "cusps": r.get("cusps", []),
                          "curves": len(r.get("curves", [])), "reason": r.get("reason")}
                         for r in records],
               "cusps": table, "out": str(out)}
    if args.json:
        print(json.dumps(summary, indent=1), file=results())
    else:
        print(f"{len(records)} atlases ({names[0]} ... {names[-1]}) on "
              f"{size} ranks in {summary['wall_time_s']:.1f} s; cusp table {out}/sweep_cusps.csv",
              file=results())
    failed = [r for r in records if r["status"] != "done"]
    for r in failed:
        print(f"granflow atlas: {task_name(field_name, r['value'])} failed: {r['reason']}",
              file=sys.stderr)
    return 1 if failed else 0
