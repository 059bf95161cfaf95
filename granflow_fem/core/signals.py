"""Sections of a run that an interrupt (SIGINT, SIGTERM) must not cut.

The command's signal handler ends a run by raising KeyboardInterrupt where the Python code
is, except inside a section, where :func:`defer_interrupt` records the interrupt and the
section raises it where it ends.  Two kinds of section:

- the writing of an output file: a KeyboardInterrupt raised inside ``np.savez`` leaves its
  zip half closed, and its clean-up prints "Exception ignored ... seek of closed file";
- a PETSc solve that calls back into Python (a SNES residual, Jacobian or monitor, a Python
  preconditioner, a TS post-step): an exception raised in a callback unwinds PETSc's C frames
  past their clean-up, so the solve ends as a PETSc error (code 101, taken for a failed
  Newton solve and retried) and leaves its vectors locked and its factorization half done;
  using those objects again fails and destroying them can crash the process.  A solve asks
  :func:`interrupt_pending` between its iterations and stops there (a Ctrl-C takes effect
  within one Newton iteration).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

_state = {"depth": 0, "pending": False}


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[None]:
    """A section (nested sections are one) at whose end a deferred interrupt is raised as
    KeyboardInterrupt, also where the section raises: the interrupt is then raised from that
    exception (which the interrupt may have caused: a solve it stopped)."""
    _state["depth"] += 1
    try:
        yield
    except BaseException as err:
        if _leave() and not isinstance(err, KeyboardInterrupt):
            raise KeyboardInterrupt from err
        raise
    if _leave():
        raise KeyboardInterrupt


def _leave() -> bool:
    """Leave a section: True where it was the outermost and an interrupt is pending (which is
    then cleared: raised once)."""
    _state["depth"] -= 1
    if _state["depth"] or not _state["pending"]:
        return False
    _state["pending"] = False
    return True


def defer_interrupt() -> bool:
    """For a signal handler: inside a section, mark the interrupt for its end and return True
    (the handler returns); else False (the handler interrupts now)."""
    if _state["depth"]:
        _state["pending"] = True
        return True
    return False


def interrupt_pending() -> bool:
    """Whether an interrupt waits for the end of the section under way: a solve that asks
    between its iterations stops early."""
    return _state["pending"]
