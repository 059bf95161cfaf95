"""CSV tables: one whole row at a time (a run that fails keeps every row so far; a refused one
changes no file), whole tables written atomically, numeric tables read back with errors that name the file and line; and a
checkpoint file rewritten every few steps."""

from __future__ import annotations

import contextlib
import csv
import io
import numbers
import os
import re
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from ..core.errors import ParameterError
from ..core.files import atomic_open, output_error, temporary


def read_csv_columns(path: Path | str, option: str) -> dict[str, np.ndarray]:
    """The numeric columns of a CSV table with a header row; errors name the file and line.
    A UTF-8 byte-order mark (spreadsheet exports) is read as nothing."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise ParameterError(f"{option} {path}: no such file") from None
    except IsADirectoryError:
        raise ParameterError(f"{option} {path}: is a directory") from None
    except (UnicodeDecodeError, csv.Error, OSError):
        raise ParameterError(f"{option} {path}: not a text CSV file") from None
    if len(rows) < 3:
        raise ParameterError(f"{option} {path}: needs a header row and at least two data rows")
    header = [h.strip() for h in rows[0]]
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ParameterError(f"{option} {path}: line {line} has {len(row)} values, the "
                                 f"header {len(header)}")
        try:
            values.append([float(x) for x in row])
        except ValueError:
            raise ParameterError(f"{option} {path}: line {line} is not numeric") from None
    table = np.array(values)
    return {name: table[:, j] for j, name in enumerate(header)}


def fmt(x) -> str | int:
    """A CSV cell: integers and booleans as integers, numbers with 12 significant digits, a
    word (a verdict: "marginal") as it is."""
    if isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_, numbers.Integral)):
        return int(x)
    return f"{float(x):.12g}"


# --- CSV series -------------------------------------------------------------------------------
class CsvSeries:
    """A CSV table written one row at a time, each row whole on the disk when ``write`` returns.

    The header and the rows kept from an earlier run are written to a temporary file next to
    the path; the first ``write`` or ``close`` renames it onto the path (before: the file there
    is untouched, so a run that fails before its first row, or whose other outputs are refused,
    leaves it as it was).  Rows are then appended to it: a run that fails or is killed keeps
    every row so far.  A row that cannot be written (a full disk) is cut off again and raises
    OutputError naming the file; :meth:`discard` drops an uncommitted table.

    Args:
        path: the file.
        columns: the header; ``write`` takes a dict with (at least) these keys.
        keep: None starts a new file.  Otherwise the file is continued: an int keeps that many
            data rows (an error if it has fewer), a callable keeps the rows (dicts of floats)
            for which it is true; later rows are dropped (they are redone).  A missing file
            with ``keep`` a callable starts a new one.
        option: the CLI option of ``path``, for messages.

    Attributes:
        rows: data rows in the file.
    """

    def __init__(self, path: Path | str, columns: Sequence[str],
                 keep: int | Callable[[dict], bool] | None = None, option: str = "--csv") -> None:
        self.path, self.columns = Path(path), list(columns)
        kept: list[list[str]] = []
        if keep is not None:
            kept = self._kept(keep, option)
        self._tmp: Path | None = temporary(self.path.parent)
        self._fd = -1
        try:
            self._fd = os.open(self._tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            self._size = 0
            self._append([self.columns, *kept])
        except BaseException:
            self.discard()
            raise
        self.rows = len(kept)

    def _kept(self, keep, option: str) -> list[list[str]]:
        try:
            with open(self.path, newline="") as f:
                old = list(csv.reader(f))
        except FileNotFoundError:
            old = []
        except (UnicodeDecodeError, csv.Error, IsADirectoryError):
            raise ParameterError(f"{option} {self.path}: not a CSV file of this run") from None
        if old and old[0] != self.columns:
            raise ParameterError(f"{option} {self.path}: has columns {','.join(old[0])}, not "
                                 f"those of this run ({','.join(self.columns)})")
        rows = [r for r in old[1:] if len(r) == len(self.columns)]   # a torn last row goes
        if isinstance(keep, int):
            if len(rows) < keep:
                raise ParameterError(f"{option} {self.path}: has {len(rows)} rows, its "
                                     f"checkpoint {keep}")
            return rows[:keep]
        out = []
        for r in rows:
            try:
                if not keep(dict(zip(self.columns, map(float, r)))):
                    break
            except ValueError:
                break
            out.append(r)
        return out

    def _append(self, rows: Sequence[Sequence]) -> None:
        """Write whole rows at the end; on a failure cut the file back to its last whole row."""
        text = io.StringIO()
        csv.writer(text).writerows(rows)
        data = text.getvalue().encode()
        try:
            done = 0
            while done < len(data):
                done += os.write(self._fd, data[done:])
        except OSError as err:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self._size)
            raise output_error(self.path, err) from None
        self._size += len(data)

    def _commit(self) -> None:
        if self._tmp is not None:
            try:
                os.fsync(self._fd)
                os.replace(self._tmp, self.path)
            except OSError as err:
                raise output_error(self.path, err) from None
            self._tmp = None

    def write(self, row: dict) -> None:
        self._commit()
        self._append([[fmt(row[c]) for c in self.columns]])
        self.rows += 1

    def close(self) -> None:
        """Commit the table and close it (every row is on the disk)."""
        if self._fd >= 0:
            try:
                self._commit()
                os.fsync(self._fd)
            except OSError as err:
                raise output_error(self.path, err) from None
            finally:
                self.discard()

    def discard(self) -> None:
        """Close the file; an uncommitted table is removed (the path is left as it was)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
            self._tmp = None

    def __enter__(self) -> "CsvSeries":
        return self

    def __exit__(self, kind, *exc) -> None:
        self.close() if kind is None or self._tmp is None else self.discard()


def write_csv(path: Path | str, columns: Sequence[str], rows: Iterable[dict]) -> Path:
    """A whole table at once (atomically)."""
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(columns))
        w.writerows([fmt(r[c]) for c in columns] for r in rows)
    return Path(path)


def write_block(path: Path | str, name: str, body: str, heading: str = "") -> Path:
    """Write ``body`` between the marker comments ``<!-- name -->`` and ``<!-- /name -->`` of
    the Markdown file ``path`` (atomically), the rest of the file kept; where the markers are
    missing, the block is appended after ``heading``."""
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    block = f"<!-- {name} -->\n{body}<!-- /{name} -->\n"
    pattern = re.compile(rf"<!-- {re.escape(name)} -->\n.*?<!-- /{re.escape(name)} -->\n", re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _: block, text)
    else:
        text = text.rstrip("\n") + f"\n\n{heading}\n\n{block}"
    with atomic_open(path, "w") as f:
        f.write(text)
    return path


class CheckpointExport:
    """A checkpoint file rewritten (atomically, by ``save(path)``) every ``every`` steps and by
    ``close`` at the end of a run."""

    def __init__(self, path: Path | str, save: Callable[[Path], None], every: int) -> None:
        self.path, self.save, self.every = Path(path), save, every

    def step(self, steps: int) -> None:
        if steps % self.every == 0:
            self.save(self.path)

    def close(self) -> None:
        self.save(self.path)
