"""What the subcommands of the ``granflow`` command share: the parameter and mesh options, the
input checks, the exit statuses and the failure of a run.

Exit status: 0 done; 1 the run failed or there is no steady state (the reason on stderr, and
in the JSON with --json); 2 bad input (the option or file is named); 3 incomplete: stopped at a
limit of its options (branch --max-points) before the end asked for (where, on stderr); 130
interrupted by Ctrl-C or kill (what was kept is listed); 141 stdout closed by its reader
(``| head``), quietly."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import ParameterError
from ..core.files import OutputError, OutputLock, check_output, make_parents, remove_stale
from ..core.parameters import (CONTINUATION, PLANES, REGISTRY, THEORIES, UNITS, Parameters,
                               continuation, make_parameters, option_specs)

_SIGNALS: list[int] = []     # SIGINT/SIGTERM received (PETSc wraps the KeyboardInterrupt)

def _parameter_options(p: argparse.ArgumentParser, theory: bool = True) -> None:
    """The plane, theory and units, then one option per parameter of the registry."""
    g = p.add_argument_group("physical parameters (defaults: the paper's Table 1)")
    g.add_argument("--plane", choices=list(PLANES), default="smooth",
                   help="parameter set of Table 1 (default smooth)")
    if theory:
        g.add_argument("--theory", choices=list(THEORIES),
                       help="p_f = 0 or 1 (default frictional-collisional)")
    g.add_argument("--units", choices=sorted(UNITS), default="cgs",
                   help=f"units of the dimensional overrides {', '.join(UNITS['cgs'])} "
                        "(default cgs)")
    for s in option_specs(exclude=() if theory else ("p_f",)):
        g.add_argument(s.flag, dest=s.dest, type=s.type, default=s.default, choices=s.choices,
                       help=s.help)


def _params(args: argparse.Namespace) -> Parameters:
    """The parameters the options give (the registry's names and units)."""
    theory = getattr(args, "theory", None)
    if theory is not None and args.p_f is not None and args.p_f != THEORIES[theory]:
        raise ParameterError(f"--pf {args.p_f:g} contradicts --theory {theory} (p_f = "
                             f"{THEORIES[theory]:g}); give one of them")
    over = {s.dest: getattr(args, s.dest, None) for s in option_specs(exclude=("friction",))}
    return make_parameters(args.plane, theory, args.units, args.friction, **over)


def _where(args: argparse.Namespace) -> str:
    """The parameters of a run, for failure messages (what was being solved); a parameter
    branch names its parameter's range, not the option it overrides."""
    p = _params(args)
    c = CONTINUATION.get(getattr(args, "parameter", None) or "depth")
    shown = ["theta", "p_f", "e", "e_w", "specularity"]
    if c.field is not None and c.field not in shown:
        shown.append(c.field)

    def value(name: str) -> str:
        unit = " deg" if REGISTRY[name].unit == "deg" else ""
        if name == c.field:
            return f"{name} from {args.lower:g} to {args.upper:g}{unit}"
        return f"{name} = {getattr(p, name):g}{unit}"

    target = [f"{k} = {getattr(args, k)}" for k in ("depth", "holdup")
              if getattr(args, k, None) is not None]
    return f"[{args.plane} plane, " + ", ".join([value(k) for k in shown] + target) + "]"


def _closures(args: argparse.Namespace):
    """The closure set of the run, made once: the paper's, with the menu's closures of
    --closures (or of the model file's CLOSURES) in place of its own, under those of --model
    (a file that cannot be used is a ModelFileError, an unknown closure or family a
    ParameterError: exit 2, one line).  The menu's constants (e, nu_min, ...) are the run's
    parameters; a run that varies one of them is refused."""
    if getattr(args, "_closures", None) is None:
        from ..physics.closures import LUN_JOHNSON_JACKSON
        from ..physics.menu import continued_constants, select
        from ..physics.modelfile import load_model

        given = getattr(args, "closures", None)

        def menu(text: str, base=LUN_JOHNSON_JACKSON):
            _check(given is None or text is given, f"--closures {given} and the model file's "
                   f"CLOSURES = {text!r} both select closures; give one of them")
            chosen = select(text, _params(args), base)
            varied = set(_varied(args))
            bound = continued_constants(chosen, varied)
            _check(not bound, f"--closures {text}: its closures hold {', '.join(bound)} fixed "
                   f"at the run's start; a run that varies {', '.join(sorted(varied))} cannot "
                   "use them")
            return chosen

        base = LUN_JOHNSON_JACKSON if given is None else menu(given)
        model = getattr(args, "model", None)
        args._closures = base if model is None else load_model(model, base, menu)
    return args._closures


def _varied(args: argparse.Namespace) -> list[str]:
    """The Parameters fields a run varies: a branch's --parameter, an atlas' --over and
    --sweep (a name that is no continuation label is taken as the field it names)."""
    sweep = getattr(args, "sweep", None)
    names = [getattr(args, "parameter", None), getattr(args, "over", None),
             sweep.partition("=")[0] if sweep else None]
    fields = []
    for name in filter(None, names):
        try:
            fields.append(continuation(name).field or "")
        except ValueError:
            fields.append(name)
    return [f for f in fields if f]


# --- exit statuses and failures -----------------------------------------------------------------
EXIT_DONE, EXIT_FAILED, EXIT_INPUT, EXIT_INCOMPLETE = 0, 1, 2, 3
EXIT_INTERRUPTED, EXIT_PIPE = 130, 141
MAX_CELLS = 20000      # mesh cells accepted (a steady state on 8000 P2 cells: 0.42 GB, 5 min)
MAX_DEPTH = 1e4        # h/d, hold-up and feed bound: the transient calls deeper layers runaway
MAX_STEPS = 100000     # time steps of one transient run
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
    if getattr(args, "model", None) or getattr(args, "closures", None):   # refused before any work
        _closures(args)


def _finite(out: dict, keys: Sequence[str], what: str) -> None:
    """Refuse a result with a non-finite value (NaN/inf is a failure, never a result)."""
    bad = [k for k in keys if not (isinstance(out.get(k), (int, float)) and
                                   math.isfinite(out[k]))]
    if bad:
        raise Failed(f"{what}: non-finite {', '.join(bad)}", dict(out, converged=False))


def _subcommand(sub, func: Callable[[argparse.Namespace], int], name: str, help: str,
                description: str, theory: bool = True, mesh: bool = False
                ) -> argparse.ArgumentParser:
    """A subcommand with the parameter options, --json and (if asked) the mesh options (a
    finite-element subcommand: it compiles forms)."""
    p = sub.add_parser(name, help=help, description=description)
    _parameter_options(p, theory)
    if mesh:
        p.add_argument("--model", metavar="FILE", help="a Python file of closures that replace "
                       "the paper's (docs/model.md §10, 'A model of your own')")
        p.add_argument("--closures", metavar="FAMILY=NAME[,...]", help="closures of the menu "
                       "in place of the paper's, e.g. radial=CarnahanStarling,viscosity=Gidaspow "
                       "(granflow closures lists them; docs/closures.md)")
        p.add_argument("--cells", type=int, default=CELLS, help="cells in the mass coordinate "
                       f"(default {CELLS}, at most {MAX_CELLS})")
        p.add_argument("--degree", type=int, default=2, choices=[1, 2, 3], help="Lagrange degree")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=func, jit=mesh)
    return p



# --- outputs ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Output:
    """One output of a run: the option that names it, its path, the files its format adds
    beside it ((what, path) pairs, e.g. ("its HDF5 file", run.h5) of an XDMF series) and, for
    a folder of files (``files`` not None), the names of the files in it (a trailing "/": a
    folder)."""

    option: str
    path: Path | str
    companions: tuple[tuple[str, Path], ...] = ()
    files: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Input:
    """An input file of a run, and the options of the outputs that may replace it (a
    checkpoint continued and rewritten: it is read whole before the first write)."""

    option: str
    path: Path | str
    replaced_by: tuple[str, ...] = ()


def _identity(path: Path) -> tuple:
    """What makes two paths one file: its device and inode if it exists, else its real path."""
    with contextlib.suppress(OSError):
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    return ("path", str(path.resolve()))


@contextlib.contextmanager
def writing(outputs: Sequence[Output], inputs: Sequence[Input] = ()) -> Iterator[None]:
    """Check every output of a run with its companions before any work, then hold them.

    Refused (ParameterError, exit 2, naming the options) before anything is created: a name
    longer than the file system allows, a folder where a file is wanted or a file where a folder
    is, a parent that is a file or not writable, two outputs that are one file (named ones and
    the companions their formats add: an XDMF series' .h5, a branch's OUT.state.npz, an atlas
    folder's files), an output that lies inside another, an output that is an input (unless the
    input is one it may replace), and an output another run is writing (its lock is held).
    Then the missing folders are made (one rule for every option), stale temporaries of killed
    runs removed, and each output's lock held until the block ends; a write that fails inside
    it (OutputError: a full disk) ends the run as Failed (exit 1) with that one line."""
    files: list[tuple[Output, str, Path, bool]] = []     # (output, label, path, a folder)
    locked: list[tuple[str, Path]] = []                  # (label, path): a lock beside each
    for out in outputs:
        first = len(files)
        folder = out.files is not None
        files.append((out, f"{out.option} {out.path}",
                      check_output(out.path, out.option, folder), folder))
        for what, path in out.companions:
            label = f"{out.option} {out.path} ({what} {path})"
            files.append((out, label, check_output(path, label), False))
        locked += [(label, path) for _, label, path, _ in files[first:]]
        for name in out.files or ():
            label = f"{out.option} {out.path} (its {name.rstrip('/')})"
            files.append((out, label, check_output(Path(out.path) / name, label,
                                                   name.endswith("/")), name.endswith("/")))
    seen: dict[tuple, str] = {}
    for _, label, path, _ in files:
        other = seen.setdefault(_identity(path), label)
        _check(other == label, f"{other} and {label} are the same file; give different files")
    for out, label, path, _ in files:
        for owner, other, inner, _ in files:
            _check(owner is out or path not in inner.parents,
                   f"{other} lies inside {label}; give different names")
    for source in inputs:
        if Path(source.path).exists():
            for out, label, path, _ in files:
                _check(_identity(path) != _identity(Path(source.path)) or
                       out.option in source.replaced_by,
                       f"{label} is the {source.option} file; give another name")
    made = make_parents([(label, p / "x" if folder else p) for _, label, p, folder in files])
    locks: list[OutputLock] = []
    try:
        for _, _, path, folder in files:
            remove_stale(path if folder else path.parent)
        for label, path in locked:
            locks.append(OutputLock(path, label))
            locks[-1].acquire()
    except BaseException:
        for lock in locks:
            lock.release()
        for d in reversed(made):
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    try:
        yield
    except OutputError as err:
        raise Failed(str(err), {"reason": str(err)}) from None
    finally:
        for lock in locks:
            lock.release()

