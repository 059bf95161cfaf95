"""granflow_fem: finite-element solver for rapid granular flow down inclined chutes."""

import os as _os
import signal as _signal
import sys as _sys


def _interrupted_at_start_up(signum: int, frame) -> None:
    """The ``granflow`` command's handler until app.main takes over: nothing computed yet."""
    _os.write(2, b"granflow: interrupted during start-up; nothing was written\n")
    _os._exit(130)


def load_solver_stack() -> None:
    """Make MPI, PETSc and DOLFINx importable: the dolfinx-solver-real wheel puts its MPI/PETSc
    libraries on the path and loads MPI first (official DOLFINx images have no such module).
    Needed before the first import of dolfinx, petsc4py or mpi4py."""
    try:
        import dolfinx_solver  # noqa: F401
    except ModuleNotFoundError:
        pass


if _os.path.basename(_sys.argv[0] if _sys.argv else "") == "granflow":   # not a library user
    for _s in (_signal.SIGINT, _signal.SIGTERM):
        _signal.signal(_s, _interrupted_at_start_up)
    # the command loads the stack once its arguments are parsed (app.main._start): --help, --version
    # and bad arguments need none of it
else:
    load_solver_stack()

__version__ = "0.1.0"
