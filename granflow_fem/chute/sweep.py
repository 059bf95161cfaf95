"""Sweeps of the regime atlas over a third parameter: the values of a sweep, and their tasks
(one atlas each) handed out over MPI ranks with dynamic load balancing, costliest first."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from .regimes import SWEEPABLE

def parse_sweep(spec: str) -> tuple[str, np.ndarray]:
    """"NAME=FROM:TO:COUNT" -> (Parameters field, the COUNT values from FROM to TO)."""
    try:
        name, rest = spec.split("=")
        lo, hi, count = rest.split(":")
        lo, hi, count = float(lo), float(hi), int(count)
    except ValueError:
        raise ValueError(f"--sweep {spec!r}: use NAME=FROM:TO:COUNT, e.g. e=0.85:0.95:11") from None
    if name not in SWEEPABLE:
        raise ValueError(f"--sweep {spec!r}: NAME is one of {sorted(set(SWEEPABLE) - {'p_f'})}")
    if count < 1 or not (math.isfinite(lo) and math.isfinite(hi)) or (count > 1 and lo == hi):
        raise ValueError(f"--sweep {spec!r}: need finite FROM != TO and COUNT >= 1")
    values = np.linspace(lo, hi, count)
    if len(np.unique(values)) < count:
        raise ValueError(f"--sweep {spec!r}: the {count} values from FROM to TO are not "
                         "distinct in double precision; give fewer or a wider range")
    return SWEEPABLE[name], values


def task_name(field: str, value: float) -> str:
    """The name of the task (and of its file) of a swept value: the shortest decimal that
    reads back as the same double (repr), so that values differing only in late digits keep
    distinct tasks, files and rows."""
    return f"{field}={float(value)!r}"




class CostlyEndFirst:
    """The tasks of a sweep, in the order of the swept parameter, handed out from its costlier
    end: the two ends first, then always the next task from the end that looks costlier.  An
    end's cost is the time of its newest finished task, or the time so far of its newest task
    while that has run longer; on a tie, the end with a task still running.  The cost of an
    atlas tends to change steadily along a swept parameter, so this hands the tasks out longest
    first, the order that keeps the tail of a sweep short, without knowing their costs in
    advance.

    Args:
        clock: the time in seconds (a test passes its own).
    """

    def __init__(self, tasks: list, clock: Callable[[], float] = time.perf_counter) -> None:
        import threading
        from collections import deque

        self._tasks, self._clock, self._lock = deque(tasks), clock, threading.Lock()
        self._newest: dict[int, list] = {}      # end (0: low, 1: high) -> [start, finished]
        # end -> (start, time) of its newest finished task
        self._last: dict[int, tuple[float, float]] = {0: (-math.inf, 0.0), 1: (-math.inf, 0.0)}
        self._running: dict[int, tuple] = {}    # rank -> (end, [start, finished]) of its task

    def _cost(self, end: int, now: float) -> tuple[float, bool]:
        start, finished = self._newest[end]
        running = not finished
        return max(self._last[end][1], now - start if running else 0.0), running

    def take(self, rank: int):
        """The next task for ``rank``, which has finished its previous one; None when none is
        left."""
        with self._lock:
            now = self._clock()
            if rank in self._running:
                end, record = self._running.pop(rank)
                record[1] = True
                if record[0] > self._last[end][0]:   # an older task of that end says less
                    self._last[end] = (record[0], now - record[0])
            if not self._tasks:
                return None
            end = (0 if 0 not in self._newest else 1 if 1 not in self._newest else
                   int(self._cost(1, now) > self._cost(0, now)))
            task = self._tasks.pop() if end else self._tasks.popleft()
            self._newest[end] = record = [now, False]
            self._running[rank] = (end, record)
            return task


def distribute(tasks: CostlyEndFirst, run: Callable[[object], None], comm=None,
               poll: float = 0.02) -> None:
    """Run ``run(task)`` for every task over the ranks of ``comm`` (default COMM_WORLD) with
    dynamic load balancing: rank 0 holds the queue and serves requests from a thread (polling,
    so it does not spin a core) while it runs tasks itself; every rank asks for the next task
    when it is free.  Returns on every rank when all tasks are done."""
    import threading

    from mpi4py import MPI

    comm = MPI.COMM_WORLD if comm is None else comm
    rank, size = comm.Get_rank(), comm.Get_size()

    if rank == 0:
        def serve() -> None:
            finished = 0
            while finished < size - 1:
                request = comm.irecv(source=MPI.ANY_SOURCE, tag=1)
                while True:
                    ready, source = request.test()
                    if ready:
                        break
                    time.sleep(poll)
                task = tasks.take(source)
                comm.send(task, dest=source, tag=2)
                finished += task is None

        server = threading.Thread(target=serve, daemon=True)
        server.start()
        while (task := tasks.take(0)) is not None:
            run(task)
        server.join()
    else:
        while True:
            comm.send(rank, dest=0, tag=1)
            task = comm.recv(source=0, tag=2)
            if task is None:
                break
            run(task)
    comm.Barrier()

