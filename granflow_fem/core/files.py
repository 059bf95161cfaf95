"""File primitives every layer may use: atomic writes, checked output paths, safe .npz reads.

A write goes to a temporary file in the same folder, is flushed and fsynced, then renamed onto
its name: a crash or an interrupt leaves the previous file whole and no partial one."""

from __future__ import annotations

import contextlib
import os
import zipfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

import numpy as np

from .errors import ParameterError



# --- files ------------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_open(path: Path | str, mode: str = "w", **kw) -> Iterator[IO]:
    """Open a temporary file next to ``path`` for writing; on a clean exit it is flushed,
    fsynced and renamed onto ``path``, on an exception removed (``path`` is left as it was)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_savez(path: Path | str, **arrays) -> None:
    """``np.savez`` through :func:`atomic_open`."""
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)


def output_path(path: Path | str, option: str) -> Path:
    """Check that ``path`` (given by ``option``) can be written: not a directory, its directory
    exists or can be made and is writable.  Raises ParameterError naming the option."""
    p = Path(path)
    if str(path) == "" or p.is_dir():
        raise ParameterError(f"{option} {str(path)!r}: is a directory, give a file name")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ParameterError(f"{option} {path}: cannot create the directory {p.parent} "
                             f"({err.strerror or err})") from None
    if not os.access(p.parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ParameterError(f"{option} {path}: not writable")
    return p


def load_npz(path: Path | str, keys: Iterable[str], option: str) -> dict[str, np.ndarray]:
    """The arrays ``keys`` of the .npz file ``path`` (given by ``option``), never unpickled;
    a missing, truncated, foreign or incomplete file raises ParameterError naming it."""
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise ParameterError(f"{option} {path}: not a granflow checkpoint of this kind "
                                     f"(no {', '.join(missing)})")
            return {k: data[k] for k in keys}
    except FileNotFoundError:
        raise ParameterError(f"{option} {path}: no such file") from None
    except IsADirectoryError:
        raise ParameterError(f"{option} {path}: is a directory") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        if isinstance(err, ParameterError):
            raise
        raise ParameterError(f"{option} {path}: not a readable .npz checkpoint (truncated or "
                             "another format)") from None
