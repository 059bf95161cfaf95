"""CSV tables: one flushed row at a time (a run that fails keeps every row so far), whole tables
written atomically, numeric tables read back with errors that name the file and line; and a
checkpoint file rewritten every few steps."""

from __future__ import annotations

import csv
import numbers
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from ..core.errors import ParameterError
from ..core.files import atomic_open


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
    """A CSV cell: integers and booleans as integers, numbers with 12 significant digits."""
    if isinstance(x, (bool, np.bool_, numbers.Integral)):
        return int(x)
    return f"{float(x):.12g}"


# --- CSV series -------------------------------------------------------------------------------
class CsvSeries:
    """A CSV table written one flushed row at a time.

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
        with atomic_open(self.path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            w.writerows(kept)
        self.rows = len(kept)
        self._file = open(self.path, "a", newline="")
        self._writer = csv.writer(self._file)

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

    def write(self, row: dict) -> None:
        self._writer.writerow([fmt(row[c]) for c in self.columns])
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def __enter__(self) -> "CsvSeries":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_csv(path: Path | str, columns: Sequence[str], rows: Iterable[dict]) -> Path:
    """A whole table at once (atomically)."""
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(columns))
        w.writerows([fmt(r[c]) for c in columns] for r in rows)
    return Path(path)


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
