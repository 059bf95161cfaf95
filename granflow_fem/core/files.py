"""File primitives every layer may use: atomic writes, checked output paths, output locks, safe
.npz reads.

Atomic writes.  A file is written under a temporary name in its own folder,
``.granflow-<pid>-<n>.tmp`` (a file, or a folder holding files of their final names when a
writer names companions itself, as meshio's XDMF does its .h5), flushed and fsynced, then
renamed onto its name: a crash, an interrupt or a full disk leaves the previous file whole and
no partial one.  A temporary is removed on every exit Python sees (exceptions, Ctrl-C,
SIGTERM); one left by a SIGKILL is removed by the next run that writes into its folder (its
process is gone).  A write that fails raises :class:`OutputError`, one line naming the file.

Output locks.  A run holds ``.<name>.lock`` (``fcntl.flock``) beside each output while it
runs, so a second run that would write the same file refuses at once instead of interleaving
with the first; the lock file is removed when the run ends (a SIGKILL leaves an unlocked one,
which the next run takes)."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import itertools
import os
import shutil
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO

import numpy as np

from .errors import ParameterError

TEMPORARY = ".granflow-{pid}-{n}.tmp"    # the temporaries of process pid in an output's folder
_COUNT = itertools.count()
FREE_MARGIN = 1 << 16                    # bytes kept free beyond a write (check_space)


class OutputError(OSError):
    """An output could not be written (a full disk, an I/O error): the message is one line that
    names the file (``errno`` the cause); what was written before stays whole."""

    def __init__(self, code: int | None, message: str) -> None:
        super().__init__(message)
        self.errno = code


def output_error(path: Path | str, err: OSError) -> OutputError:
    """The one-line OutputError of a failed write of ``path``."""
    if isinstance(err, OutputError):
        return err
    if err.errno == errno.ENOSPC or "errno = 28" in str(err):    # h5py gives no errno
        reason = os.strerror(errno.ENOSPC)
    else:
        reason = err.strerror or (str(err).splitlines() or [type(err).__name__])[0]
    return OutputError(err.errno, f"cannot write {path}: {reason}")


# --- temporaries ------------------------------------------------------------------------------
def temporary(folder: Path | str) -> Path:
    """A new temporary name of this process in ``folder`` (nothing is created)."""
    return Path(folder) / TEMPORARY.format(pid=os.getpid(), n=next(_COUNT))


def remove(path: Path) -> None:
    """Remove a file or a folder tree, if there."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def remove_stale(folder: Path | str) -> None:
    """Remove the temporaries in ``folder`` of processes that are gone (killed by SIGKILL)."""
    with contextlib.suppress(OSError):
        for tmp in Path(folder).glob(TEMPORARY.format(pid="*", n="*")):
            try:
                pid = int(tmp.name.split("-")[1])
                os.kill(pid, 0)
            except ProcessLookupError:
                remove(tmp)
            except (ValueError, IndexError, PermissionError):
                pass


def fsync(path: Path | str) -> None:
    """Flush a file's (or a folder's entries') data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_paths(paths: Sequence[Path | str]) -> Iterator[list[Path]]:
    """Paths of the same names as ``paths`` (all in one folder) in a private temporary folder
    there, for a writer that names files itself; on a clean exit each file written is fsynced
    and renamed onto its path in the order given (companions first, the file that names them
    last), on any exception the temporaries are removed and the paths left as they were.  An
    OSError of the writer or the renames is raised as OutputError naming ``paths[0]``."""
    paths = [Path(p) for p in paths]
    folder = paths[0].parent
    tmp = temporary(folder)
    try:
        tmp.mkdir()
        staged = [tmp / p.name for p in paths]
        yield staged
        for s in staged:
            if s.exists():
                fsync(s)
        for s, p in zip(staged, paths):
            if s.exists():
                os.replace(s, p)
        fsync(folder)
    except OSError as err:
        raise output_error(paths[0], err) from None
    finally:
        remove(tmp)


@contextlib.contextmanager
def atomic_open(path: Path | str, mode: str = "w", **kw) -> Iterator[IO]:
    """Open a temporary file next to ``path`` for writing; on a clean exit it is flushed,
    fsynced and renamed onto ``path``, on an exception removed (``path`` is left as it was)."""
    path = Path(path)
    tmp = temporary(path.parent)
    try:
        with open(tmp, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        raise output_error(path, err) from None
    finally:
        tmp.unlink(missing_ok=True)


def atomic_savez(path: Path | str, **arrays) -> None:
    """``np.savez`` through :func:`atomic_open`."""
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)


def check_space(path: Path | str, nbytes: int) -> None:
    """Raise OutputError (no space) naming ``path`` unless its file system has ``nbytes`` and
    FREE_MARGIN free: for writers (HDF5) that cannot be trusted to fail cleanly on a full
    disk."""
    try:
        st = os.statvfs(Path(path).parent)
    except OSError:
        return
    if st.f_bavail * st.f_frsize < nbytes + FREE_MARGIN:
        raise OutputError(errno.ENOSPC, f"cannot write {path}: {os.strerror(errno.ENOSPC)} "
                          f"({st.f_bavail * st.f_frsize} bytes free)")


# --- output paths -----------------------------------------------------------------------------
def name_max(folder: Path) -> int:
    """The longest file name the file system of ``folder`` (or its nearest existing parent)
    allows, in bytes."""
    while not os.path.exists(folder) and folder != folder.parent:
        folder = folder.parent
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def lock_path(path: Path) -> Path:
    """The lock file of the output ``path``."""
    return path.parent / f".{path.name}.lock"


def check_output(path: Path | str, option: str, folder: bool = False) -> Path:
    """Check, touching nothing, that ``path`` (given by ``option``) can be written as a file
    (``folder``: as a folder): a name the file system allows (with its lock file's), not a
    folder (a file), in a folder that exists or can be created and is writable.  Returns the
    absolute path; raises ParameterError naming the option."""
    text = str(path)
    if text == "":
        raise ParameterError(f"{option}: give a {'folder' if folder else 'file'} name")
    p = Path(os.path.abspath(text))
    longest = name_max(p.parent)
    for part in (*p.parts[1:-1], lock_path(p).name):
        if len(os.fsencode(part)) > longest:
            raise ParameterError(f"{option} {text[:60]}...: the name {part[:40]}... is "
                                 f"{len(os.fsencode(part))} bytes, longer than the "
                                 f"{longest} this file system allows"
                                 + (" (with the lock file's '.' and '.lock')"
                                    if part == lock_path(p).name else ""))
    try:
        is_dir = p.is_dir()
        exists = p.exists() or p.is_symlink()
    except OSError as err:
        raise ParameterError(f"{option} {text}: {err.strerror or err}") from None
    if folder and exists and not is_dir:
        raise ParameterError(f"{option} {text}: is a file, give a folder")
    if not folder and is_dir:
        raise ParameterError(f"{option} {text!r}: is a directory, give a file name")
    parent = p.parent
    while not os.path.exists(parent):
        parent = parent.parent
    if not parent.is_dir():
        raise ParameterError(f"{option} {text}: cannot create the directory {p.parent} "
                             f"({parent} is a file)")
    target = p if exists else parent
    writable = os.access(target, os.W_OK | (os.X_OK if target.is_dir() else 0))
    if not writable or not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(f"{option} {text}: not writable"
                             + (f" (the directory {parent})" if target == parent else ""))
    return p


def make_parents(paths: Iterable[tuple[str, Path]]) -> list[Path]:
    """Create the missing folders of the (label, path) pairs; returns those created (outermost
    first).  Raises ParameterError starting with the label of a folder that cannot be made."""
    made: list[Path] = []
    for label, p in paths:
        for d in reversed(p.parents):
            if not os.path.isdir(d):
                try:
                    d.mkdir()
                except OSError as err:
                    raise ParameterError(f"{label}: cannot create the directory {d} "
                                         f"({err.strerror or err})") from None
                made.append(d)
    return made


class OutputLock:
    """The lock of the output ``path``, held from :meth:`acquire` to :meth:`release` (the lock
    file is then removed).  Raises ParameterError starting with ``label`` (the option and the
    file as given) if another run holds it."""

    def __init__(self, path: Path, label: str) -> None:
        self.path, self.label, self.fd = lock_path(path), label, None

    def acquire(self) -> None:
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as err:
                raise ParameterError(f"{self.label}: cannot create its lock file {self.path} "
                                     f"({err.strerror})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise ParameterError(f"{self.label}: another granflow run (pid {holder}) is "
                                     "writing it; wait for it or give another name") from None
            try:                                    # the file we locked is still the lock
                current = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except OSError:
                current = False
            if not current:                         # removed by its holder meanwhile: again
                os.close(fd)
                continue
            with contextlib.suppress(OSError):      # the holder's pid, for the message
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self.fd = fd
            return

    def release(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                self.path.unlink()
            os.close(self.fd)
            self.fd = None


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
