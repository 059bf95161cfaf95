"""What a command shows while it runs and when it ends: a progress line on stderr and the
JSON or key: value summary on stdout."""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import threading
import time
from collections.abc import Iterator
from typing import TextIO

import numpy as np



# --- progress and summaries -------------------------------------------------------------------
class Progress:
    """One status line on ``stream`` (default stderr) for long runs.

    On a terminal the line is rewritten in place (at most every ``interval`` s); otherwise a
    full line is written every ``every`` s, so that a log of a long run shows it is alive."""

    def __init__(self, stream=None, interval: float = 0.2, every: float = 30.0) -> None:
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.period = interval if self.tty else every
        self._last = -math.inf if self.tty else time.perf_counter()
        self._shown = False

    def update(self, message: str) -> None:
        now = time.perf_counter()
        if now - self._last < self.period:
            return
        self._last = now
        self.stream.write("\r\033[K" + message if self.tty else message + "\n")
        self.stream.flush()
        self._shown = self.tty

    @contextlib.contextmanager
    def ticking(self, message: str) -> Iterator[None]:
        """Show ``message`` and the elapsed time while the block runs (a solve that has no
        steps of its own to report)."""
        stop, t0 = threading.Event(), time.perf_counter()

        def tick() -> None:
            while not stop.wait(1.0):
                self.update(f"{message}, {time.perf_counter() - t0:.0f} s")

        thread = threading.Thread(target=tick, daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
            self.done()

    def done(self) -> None:
        """Clear the terminal line."""
        if self._shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._shown = False


def clean(obj):
    """JSON-safe: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


_RESULTS: list[TextIO] = []      # the command's own stdout, once the libraries' is stderr


def results() -> TextIO:
    """Where a command's results go: stdout, which :func:`results_only_on_stdout` keeps for
    them alone."""
    return _RESULTS[-1] if _RESULTS else sys.stdout


def results_only_on_stdout() -> None:
    """Keep stdout for the command's own output (one JSON document with --json): what PETSc
    prints (-snes_monitor, -help, -log_view; petsc4py writes it to Python's sys.stdout) and
    what compiled libraries print to file descriptor 1 goes to stderr.  Descriptor 1 becomes a
    copy of 2, sys.stdout is sys.stderr, and :func:`results` writes to the original stdout."""
    sys.stdout.flush()
    original = os.dup(1)
    os.dup2(2, 1)
    _RESULTS.append(open(original, "w", closefd=True))
    sys.stdout = sys.stderr


def emit(result: dict, as_json: bool, stream=None) -> None:
    """A command's summary on stdout: JSON, or ``key: value`` lines without the profiles."""
    stream = stream or results()
    result = clean(result)
    if as_json:
        stream.write(json.dumps(result, indent=2) + "\n")
    else:
        stream.write("".join(f"{key:>18}: {val}\n" for key, val in result.items()
                             if key != "profiles"))
    stream.flush()
