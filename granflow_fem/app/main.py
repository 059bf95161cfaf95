"""The ``granflow`` command line: steady states, branches, time stepping, stability, Haff's
analytic theory, the explicit locked flow and the regime atlas (one module per subcommand; what
they share in :mod:`.options`).

Exit status: 0 done; 1 the run failed or there is no steady state (the reason on stderr, and
in the JSON with --json); 2 bad input (the option or file is named); 3 incomplete: stopped at a
limit of its options (branch --max-points) before the end asked for (where, on stderr); 130
interrupted by Ctrl-C or kill (what was kept is listed); 141 stdout closed by its reader
(``| head``), quietly.
Every output goes through :mod:`granflow_fem.io`; see docs/cli.md."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

from .. import __version__, _interrupted_at_start_up, load_solver_stack
from ..core.signals import defer_interrupt
from ..io.console import emit, results, results_only_on_stdout
from ..io.xdmf import load_h5py
from . import analytic, atlas, branch, closures, stability, steady, transient
from .options import (EXIT_DONE, EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_PIPE,
                      _SIGNALS, Failed, _common_checks, _interrupted, _params, _subcommand,
                      _where)

_STOP = (signal.SIGINT, signal.SIGTERM)
_READY = False               # main() has started the subcommand (before: start-up)


def _on_signal(signum: int, frame) -> None:
    """SIGINT/SIGTERM: end the run as Ctrl-C does, once (a second signal is ignored while the
    outputs are closed and the summary written), once the file being written or the PETSc
    solve under way, if any, has come to a safe end (the end of the write, of the Newton
    iteration: :mod:`granflow_fem.core.signals`).  During start-up (imports of compiled
    modules, where a KeyboardInterrupt can crash the interpreter at exit) exit at once:
    nothing has been computed."""
    if not _READY:
        _interrupted_at_start_up(signum, frame)
    _SIGNALS.append(signum)
    for s in _STOP:
        signal.signal(s, signal.SIG_IGN)
    if not defer_interrupt():      # an output being written: interrupted once it is whole
        raise KeyboardInterrupt


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand; it imports nothing of PETSc, DOLFINx or MPI."""
    parser = argparse.ArgumentParser(
        prog="granflow",
        description="Fully developed granular flow down an inclined plane (Anderson & Jackson "
                    "1992): finite-element steady states and branches, time stepping, linear "
                    "stability, Haff's analytic theory, the explicit locked-flow solution and "
                    "the regime atlas. Results are dimensionless as in the paper: "
                    "depth h/d, hold-up H = mass per area/(rho_p d), mdot* = mdot/(rho_p "
                    "sqrt(g d^3)), u* = u/sqrt(g h sin theta), T* = T/(g d cos theta).")
    parser.add_argument("--version", action="version", version=f"granflow {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    for command in (steady, branch, analytic, transient, stability, closures):
        command.add_arguments(sub)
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


def _number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _petsc_options(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split PETSc's options from granflow's, as any PETSc program does: every argument with a
    single dash (-snes_monitor, -log_view, -help, -granflow_closed_inv_snes_max_it 2) goes to
    PETSc's options database with its value; ``-h`` and the double-dash options are ours.  A
    value is the next token unless that starts with a dash (a negative number is a value)."""
    def is_value(tok: str) -> bool:
        return _number(tok) or not tok.startswith("-")

    rest, petsc, i = [], [], 0
    while i < len(argv):
        tok = argv[i]
        if tok.startswith("-") and not tok.startswith("--") and tok != "-h" \
                and not _number(tok) and len(tok) > 1:
            takes_value = i + 1 < len(argv) and is_value(argv[i + 1])
            petsc += argv[i:i + 1 + takes_value]
            i += 1 + takes_value
        else:
            rest.append(argv[i])
            i += 1
    return rest, petsc


# subcommands that use all MPI ranks; every other one is a single serial run
PARALLEL_COMMANDS = ("atlas",)


def _start(argv: list[str], process: bool = False) -> argparse.Namespace:
    """Start-up: parse the arguments; start PETSc (on rank 0 alone for a single run under
    mpiexec, with the user's solver options, without PETSc's own signal handlers) and, for a
    finite-element subcommand, import DOLFINx and the model; from then on signals end the run
    cleanly.  ``args.serial`` is set when the other ranks only wait."""
    global _READY
    _READY = False
    for s in _STOP:
        signal.signal(s, _on_signal)
        signal.siginterrupt(s, False)   # C code's system calls resume after the handler
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)     # a closed pipe: BrokenPipeError
    argv, petsc = _petsc_options(argv)
    args = build_parser().parse_args(_negative_values(argv))     # --help, --version: stdout
    if process:
        results_only_on_stdout()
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
            importlib.import_module("granflow_fem.chute.steady")
            if getattr(args, "xdmf", None):
                load_h5py()
    _READY = True
    return args


def _serial_run(args: argparse.Namespace) -> int:
    """The subcommand; under mpiexec a single-run subcommand runs on rank 0 only (one JSON
    document, one writer of each file) and the other ranks wait, without spinning and
    ignoring SIGINT/SIGTERM (rank 0 reports an interrupt), for its exit status, which
    :func:`_main` sends them once it is decided."""
    if not args.serial:
        return _run(args)
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    if comm.rank > 0:
        for s in _STOP:
            signal.signal(s, signal.SIG_IGN)
        request = comm.irecv(source=0)
        while not (reply := request.test())[0]:
            time.sleep(0.05)
        return reply[1]
    print(f"granflow {args.command}: a single run is serial: rank 0 of {comm.size} runs it and "
          "the other ranks wait (a parallel sweep: granflow atlas)", file=sys.stderr)
    return _run(args)


def _tell_waiting_ranks(args: argparse.Namespace | None, status: int) -> None:
    """Rank 0 of a single run under mpiexec: send the run's exit status to the waiting ranks."""
    if args is None or not args.serial:
        return
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        for rank in range(1, comm.size):
            comm.send(status, dest=rank)


def _mpi_world():
    """COMM_WORLD when this process is one of several MPI ranks, else None."""
    mpi = sys.modules.get("mpi4py.MPI")
    return mpi.COMM_WORLD if mpi is not None and mpi.COMM_WORLD.size > 1 else None


def _quiet_rank() -> bool:
    """A rank other than 0 under mpiexec: bad input (the same on every rank) is said by rank 0."""
    comm = _mpi_world()
    return comm is not None and comm.rank > 0


ABORT_GRACE_S = 5.0   # a rank > 0 with bad input waits this long for rank 0 to say it


def _end_rank(status: int) -> int:
    """The end of one rank under mpiexec.  Done: return (MPI finalizes with the other ranks).
    Otherwise end this process at once, its message written: mpiexec then stops every other
    rank (a rank waiting for a task, a reply or the finalization would wait forever) and exits
    with this status.  A rank > 0 with bad input first gives rank 0, which meets the same
    input, ABORT_GRACE_S to say it once and end the run."""
    if status == EXIT_DONE:
        return status
    with contextlib.suppress(OSError, ValueError):
        results().flush()
    sys.stderr.flush()
    if status == EXIT_INPUT and _quiet_rank():
        time.sleep(ABORT_GRACE_S)
    os._exit(status)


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


def _writable(folder: Path) -> str | None:
    """None if files can be made in ``folder`` (made if missing), else why not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            return None
    except OSError as err:
        return err.strerror or str(err)


def _jit_cache(command: str) -> None:
    """Make FFCx compile into a cache it can write, before the first compile: its default
    $XDG_CACHE_HOME/fenics (an empty XDG_CACHE_HOME is unset, as the XDG specification says;
    DOLFINx would take the working folder), or where that cannot be written (a read-only HOME
    or cache) a folder of this user in the temporary folder, said in one line on stderr."""
    from dolfinx import jit

    default = jit.DOLFINX_DEFAULT_JIT_OPTIONS["cache_dir"]
    if not os.environ.get("XDG_CACHE_HOME"):
        jit.DOLFINX_DEFAULT_JIT_OPTIONS["cache_dir"] = (Path.home() / ".cache" / "fenics",
                                                         default[1])
    cache = Path(jit.get_options()["cache_dir"])
    why = _writable(cache)
    if why is None:
        return
    fallback = Path(tempfile.gettempdir()) / f"granflow-jit-{os.getuid()}"
    if _writable(fallback) is not None or fallback.stat().st_uid != os.getuid():
        fallback = Path(tempfile.mkdtemp(prefix="granflow-jit-"))
    print(f"granflow {command}: the JIT cache {cache} cannot be written ({why}); compiling in "
          f"{fallback} (set XDG_CACHE_HOME to a writable folder)",
          file=sys.stderr)
    jit.DOLFINX_DEFAULT_JIT_OPTIONS["cache_dir"] = (fallback, default[1])


def _matplotlib_folder() -> None:
    """Where matplotlib's config or cache folder cannot be written (a read-only HOME or
    XDG_CACHE_HOME), one of this user's in the temporary folder, set before matplotlib is
    imported: it would otherwise warn on stderr (the JIT cache's line says what to set)."""
    if os.environ.get("MPLCONFIGDIR"):
        return
    home = Path.home()
    config = Path(os.environ.get("XDG_CONFIG_HOME") or home / ".config") / "matplotlib"
    cache = Path(os.environ.get("XDG_CACHE_HOME") or home / ".cache") / "matplotlib"
    if _writable(config) is None and _writable(cache) is None:
        return
    folder = Path(tempfile.gettempdir()) / f"granflow-matplotlib-{os.getuid()}"
    if _writable(folder) is None:
        os.environ["MPLCONFIGDIR"] = str(folder)


def _run(args: argparse.Namespace) -> int:
    """The subcommand; a form whose compile lock is held (a compile interrupted less than
    JIT_STALE_S ago, or still running in another process) is compiled in a private cache."""
    _common_checks(args)
    if not args.jit:
        return args.func(args)
    from dolfinx import jit

    _jit_cache(args.command)
    _matplotlib_folder()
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
        os.dup2(os.open(os.devnull, os.O_WRONLY), results().fileno())
    return EXIT_PIPE


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; the exit status is 0 done, 1 failed (the reason on stderr),
    2 bad input (the option or file named), 3 stopped at an option's limit before the end
    (where, on stderr), 130 interrupted (what was kept on stderr), 141 stdout closed by its
    reader.

    As the ``granflow`` command (no ``argv``) the process then ends at once: every output is
    closed and synced, and the interpreter's shutdown (MPI/PETSc finalization, where a signal
    would kill it or print a traceback) has nothing left to do."""
    if argv is not None:
        return _main(argv)
    try:
        status = _main(sys.argv[1:], process=True)
    except BaseException:             # a bug: its traceback, and under mpiexec every rank ends
        if _mpi_world() is None:
            raise
        traceback.print_exc()
        status = EXIT_FAILED
    if _mpi_world() is not None:
        return _end_rank(status)
    try:
        results().flush()
    except BrokenPipeError:
        status = _quiet_broken_pipe()
    _finalize_petsc()
    sys.stderr.flush()
    os._exit(status)


def _finalize_petsc() -> None:
    """PETSc's finalization where it prints (-log_view, -options_left, -memory_view ...): the
    fast exit of the command would skip it.  Nothing to do where PETSc never started."""
    petsc = sys.modules.get("petsc4py.PETSc")
    if petsc is None or not petsc.Sys.isInitialized() or petsc.Sys.isFinalized():
        return
    options = petsc.Options()
    if any(options.hasName(name) for name in ("log_view", "options_left", "memory_view",
                                              "malloc_dump", "log_summary")):
        with contextlib.suppress(Exception):
            petsc._finalize()


def _main(argv: list[str], process: bool = False) -> int:
    """The run's exit status; rank 0 of a single run under mpiexec sends it to the others.
    ``process``: as the ``granflow`` process, whose stdout holds its results alone once the
    arguments are parsed and which ends after the run (see :func:`_status`)."""
    started: list[argparse.Namespace] = []
    status = EXIT_FAILED
    try:
        status = _status(argv, started, process)
        return status
    finally:
        _tell_waiting_ranks(started[0] if started else None, status)


def _status(argv: list[str], started: list[argparse.Namespace], process: bool = False) -> int:
    """The run of ``argv`` and its exit status; ``started`` gets the parsed arguments.  The
    signal handlers in place before are restored at the end, except in the ``granflow``
    process, which ignores SIGINT/SIGTERM from then on: the run is over, its outputs closed,
    and a second Ctrl-C must not interrupt the exit (a traceback, or the start-up handler's
    "nothing was written")."""
    global _READY
    previous = {s: signal.getsignal(s) for s in _STOP}
    command = argv[0] if argv else ""
    _SIGNALS.clear()
    try:
        args = _start(list(argv), process)
        started.append(args)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)   # non-finite results are refused
            try:
                return _serial_run(args)
            except BrokenPipeError:
                return _quiet_broken_pipe()
            except Failed as err:
                if _SIGNALS:           # a failure the interrupt caused (a cut write, a solve)
                    raise KeyboardInterrupt from err
                if args.json and err.result is not None:
                    emit(err.result, True)
                print(f"granflow {args.command}: {err} {_where(args)}", file=sys.stderr)
                return EXIT_FAILED
            except ValueError as err:  # ParameterError, and validation in solvers/analytic
                if _SIGNALS:
                    raise KeyboardInterrupt from err
                if not _quiet_rank():
                    print(f"granflow {args.command}: error: {err}", file=sys.stderr)
                return EXIT_INPUT
            except MemoryError as err:
                if _SIGNALS:
                    raise KeyboardInterrupt from err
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
        for s, handler in previous.items():   # first: a signal now must not end the exit
            signal.signal(s, signal.SIG_IGN if process else handler)
        _READY = False


if __name__ == "__main__":
    sys.exit(main())
