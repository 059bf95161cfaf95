"""granflow's main with a failure injected on one MPI rank of an atlas sweep (issue 20), for
tests/test_reliable_answers.py and benchmarks/redteam.py:

    mpiexec -n 2 python tests/rank_failure.py RANK GRANFLOW-ARGS...

Rank RANK raises RuntimeError("injected failure") where its atlas would run; every rank must
end, with the error said once."""

import sys

from granflow_fem.app import atlas, main as cli

failing, original = int(sys.argv[1]), atlas._run_atlas
MESSAGE = "injected failure"     # said once: a traceback quotes the raising line, not this one


def run_atlas(a, args, report):
    from mpi4py import MPI
    if MPI.COMM_WORLD.rank == failing:
        raise RuntimeError(MESSAGE)
    return original(a, args, report)


atlas._run_atlas = run_atlas
sys.argv = ["granflow", *sys.argv[2:]]
sys.exit(cli.main())
