"""granflow's main with a signal sent from inside a PETSc solve (issue 20), for
tests/test_signals.py and benchmarks/redteam.py:

    python tests/signalled.py METHOD K SIG GRANFLOW-ARGS...

The K-th call of BorderedSystem.METHOD (a callback of the SNES or TS solve) sends signal SIG to
the process itself; the calls of METHOD after it are counted on stderr as
``calls after the signal: N``, and the exit status is granflow's."""

import os
import sys

from granflow_fem.app import main as cli
from granflow_fem.solvers import bordered

method, k, sig = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
original, calls = getattr(bordered.BorderedSystem, method), [0]


def wrapper(self, *args, **kwargs):
    calls[0] += 1
    if calls[0] == k:
        os.kill(os.getpid(), sig)
    return original(self, *args, **kwargs)


setattr(bordered.BorderedSystem, method, wrapper)
status = cli.main(sys.argv[4:])
print(f"calls after the signal: {calls[0] - k}", file=sys.stderr)
sys.exit(status)
