"""Sections of a run that an interrupt must not cut: the writing of an output file (a
KeyboardInterrupt raised inside ``np.savez`` leaves its zip half closed, and its clean-up
prints "Exception ignored ... seek of closed file").  The command's signal handler asks
:func:`defer_interrupt` first; inside a :func:`deferred_interrupt` section the interrupt is
raised where the section ends."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

_state = {"depth": 0, "pending": False}


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[None]:
    """A section (nested sections are one) at whose end a deferred interrupt is raised as
    KeyboardInterrupt; where the section raises, its exception goes on and the interrupt is
    dropped (the handler has recorded the signal)."""
    _state["depth"] += 1
    try:
        yield
    except BaseException:
        _state["depth"] -= 1
        if not _state["depth"]:
            _state["pending"] = False
        raise
    _state["depth"] -= 1
    if not _state["depth"] and _state["pending"]:
        _state["pending"] = False
        raise KeyboardInterrupt


def defer_interrupt() -> bool:
    """For a signal handler: inside a section, mark the interrupt for its end and return True
    (the handler returns); else False (the handler interrupts now)."""
    if _state["depth"]:
        _state["pending"] = True
        return True
    return False
