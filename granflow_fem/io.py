"""Everything granflow writes or reads back: one output layer for the CLI, figures and demos.

Export objects (each writes as it goes, so that a run that fails or is interrupted keeps
everything reported so far):

:class:`CsvSeries`
    a CSV table, one flushed row per ``write`` (``csv.writer``); ``keep`` continues an existing
    file of the same columns (a restart or ``--resume``) instead of truncating it.
:class:`ProfileSeries`
    an XDMF 3 + HDF5 series of 1-D profiles, one line mesh per step (ParaView, meshio, h5py).
:class:`Progress`
    one status line on stderr: updated in place on a terminal, a full line now and then when
    stderr is a file or pipe.
:func:`emit`
    the JSON (``--json``) or ``key: value`` summary of a command.
:class:`BranchRecorder`
    the one consumer of :meth:`granflow_fem.chute.Chute.branch`: sorts its items into points
    and events, adds each point's stability and keeps the last point.

Files: :func:`atomic_open` (temporary file, fsync, rename: a crash leaves the previous file
whole) is the only way checkpoints and indexes are written; :func:`output_path` checks an
output path before a run starts; :func:`load_npz` opens an .npz checkpoint safely (no pickle)
and names the file in every error; :func:`read_csv_columns` reads a numeric CSV table.

Profile series layout::

    series.xdmf                   Domain / Grid (Collection, Temporal) / Grid step_<i> ...
    series.h5                     /step_<i>/geometry (n, 3), /step_<i>/topology (n-1, 2),
                                  /step_<i>/<name> (n,) for every profile

Each step is a 1-D line mesh whose vertices are the physical depth coordinate y~ = y/d of that
profile, stored as 3-D points (y~, 0, 0) (the depth runs along x).  Every 1-D array of the
profiles with as many entries as ``profiles["y"]`` becomes point data (float64, so values
round-trip exactly); plain numbers (depth, mdot*, t~, ...) become ``Center="Grid"`` attributes
(one value per step: ParaView shows them as field data) and HDF5 attributes of the step group.
DataItems name the HDF5 file by its bare name, which readers resolve next to the .xdmf.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import numbers
import os
import sys
import threading
import time
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO
from xml.etree import ElementTree as ET

import numpy as np

from .params import ParameterError

ENDS = ("asymptote", "end")        # events by which a branch ends inside its range
BRANCH_COLUMNS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean",
                  "nu_surface")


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


def read_csv_columns(path: Path | str, option: str) -> dict[str, np.ndarray]:
    """The numeric columns of a CSV table with a header row; errors name the file and line."""
    try:
        with open(path, newline="") as f:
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


# --- profile series ---------------------------------------------------------------------------
class ProfileSeries:
    """Write a series of 1-D profiles (one line mesh per step) to ``path`` (.xdmf) + .h5.

    Args:
        path: the .xdmf file; the data go to the .h5 file of the same name next to it.
        keep: None overwrites both files; a Time value continues an existing series, keeping
            its steps up to that time (a restart from a checkpoint at that time).

    Crash safety: the HDF5 file is opened, appended and closed within each ``write``, and the
    XDMF file is then rewritten atomically.  After every ``write`` returns both files on disk
    are complete, so a run that dies keeps every step written so far, and a reader can open the
    series while it is still growing.

    Attributes:
        path, h5_path: the two files.
        keys: the Time values written so far.
    """

    def __init__(self, path: Path | str, keep: float | None = None) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() != ".xdmf":
            self.path = self.path.with_suffix(self.path.suffix + ".xdmf")
        self.h5_path = self.path.with_suffix(".h5")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.keys: list[float] = []
        self._grids: list[ET.Element] = []
        self._closed = False
        if keep is not None and self.path.is_file() and self.h5_path.is_file():
            self._continue(keep)
        else:
            with load_h5py().File(self.h5_path, "w"):
                pass
        self._flush_xdmf()

    def _continue(self, keep: float) -> None:
        try:
            grids = [g for g in ET.parse(self.path).getroot().iter("Grid")
                     if g.get("GridType") == "Uniform"]
        except ET.ParseError:
            raise ParameterError(f"--xdmf {self.path}: not an XDMF file") from None
        for grid in grids:
            key = float(grid.find("Time").get("Value"))
            if key > keep or grid.get("Name") != f"step_{len(self.keys)}":
                break
            self._grids.append(grid)
            self.keys.append(key)
        with load_h5py().File(self.h5_path, "a") as f:
            for name in list(f):
                if name.startswith("step_") and int(name[5:]) >= len(self.keys):
                    del f[name]

    # --- context manager --------------------------------------------------------------------
    def __enter__(self) -> "ProfileSeries":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Finish the series (every step is already on disk; further writes are refused)."""
        if not self._closed:
            self._flush_xdmf()
            self._closed = True

    # --- writing ---------------------------------------------------------------------------
    def write(self, key: float, profiles: dict) -> None:
        """Add one step: the profiles at Time = ``key``.

        Args:
            key: the Time value of the step (a time, or a point number along a branch).
            profiles: a dict like :meth:`granflow_fem.model.ChuteModel.profiles` returns; it
                needs "y" (the depth coordinate y~, increasing, at least two nodes).  Every other
                1-D array of the same length is written as point data; numbers as Grid values.
        """
        if self._closed:
            raise ValueError(f"{self.path} is closed")
        key = float(key)
        if not math.isfinite(key):
            raise ValueError(f"key = {key} must be finite")
        if "y" not in profiles:
            raise KeyError('profiles needs the depth coordinate "y"')
        y = np.asarray(profiles["y"], dtype=np.float64)
        if y.ndim != 1 or y.size < 2:
            raise ValueError(f'profiles["y"] must be a 1-D array of 2 or more nodes, not {y.shape}')
        n = y.size
        fields = {}
        scalars = {}
        for name, value in profiles.items():
            if isinstance(value, numbers.Real) and not isinstance(value, bool):
                scalars[name] = float(value)
                continue
            arr = np.asarray(value)
            if arr.ndim == 1 and arr.size == n and np.issubdtype(arr.dtype, np.number):
                fields[name] = arr.astype(np.float64)

        step = len(self.keys)
        group = f"step_{step}"
        geometry = np.zeros((n, 3))
        geometry[:, 0] = y
        topology = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1).astype(np.int64)
        with load_h5py().File(self.h5_path, "a") as f:
            if group in f:                   # left over from an interrupted write
                del f[group]
            g = f.create_group(group)
            g.attrs["time"] = key
            for name, value in scalars.items():
                g.attrs[name] = value
            g.create_dataset("geometry", data=geometry)
            g.create_dataset("topology", data=topology)
            for name, arr in fields.items():
                g.create_dataset(name, data=arr)

        self._grids.append(self._grid(step, key, n, fields, scalars))
        self.keys.append(key)
        self._flush_xdmf()

    # --- XDMF ------------------------------------------------------------------------------
    def _item(self, parent: ET.Element, shape: tuple[int, ...], dataset: str,
              number_type: str = "Float", precision: int = 8) -> None:
        item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, shape)),
                             NumberType=number_type, Precision=str(precision), Format="HDF")
        item.text = f"{self.h5_path.name}:/{dataset}"

    def _grid(self, step: int, key: float, n: int, fields: dict, scalars: dict) -> ET.Element:
        grid = ET.Element("Grid", Name=f"step_{step}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(key))
        topo = ET.SubElement(grid, "Topology", TopologyType="Polyline", NodesPerElement="2",
                             NumberOfElements=str(n - 1))
        self._item(topo, (n - 1, 2), f"step_{step}/topology", "Int", 8)
        geo = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
        self._item(geo, (n, 3), f"step_{step}/geometry")
        for name in fields:
            att = ET.SubElement(grid, "Attribute", Name=name, AttributeType="Scalar",
                                Center="Node")
            self._item(att, (n,), f"step_{step}/{name}")
        for name, value in scalars.items():
            att = ET.SubElement(grid, "Attribute", Name=name, AttributeType="Scalar",
                                Center="Grid")
            item = ET.SubElement(att, "DataItem", Dimensions="1", NumberType="Float",
                                 Precision="8", Format="XML")
            item.text = repr(value)
        return grid

    def _flush_xdmf(self) -> None:
        root = ET.Element("Xdmf", Version="3.0")
        domain = ET.SubElement(root, "Domain")
        collection = ET.SubElement(domain, "Grid", Name="profiles", GridType="Collection",
                                   CollectionType="Temporal")
        collection.extend(self._grids)
        ET.indent(root)
        with atomic_open(self.path, "w") as f:
            f.write('<?xml version="1.0"?>\n')
            f.write(ET.tostring(root, encoding="unicode"))
            f.write("\n")


def load_h5py():
    """The h5py module, imported only where a profile series is written or read (its import
    takes about 40 ms of every command's start-up otherwise)."""
    import h5py

    return h5py

def read_profile_series(path: Path | str) -> list[tuple[float, dict]]:
    """Read a series written by :class:`ProfileSeries`: [(key, {name: array, "y": ...}), ...].

    Uses h5py and the XDMF index only (no meshio), so each step keeps its own geometry; the
    per-step numbers come back as floats.
    """
    path = Path(path)
    root = ET.parse(path).getroot()
    out = []
    with load_h5py().File(path.with_suffix(".h5"), "r") as f:
        for grid in root.iter("Grid"):
            if grid.get("GridType") != "Uniform":
                continue
            key = float(grid.find("Time").get("Value"))
            g = f[grid.get("Name")]
            data = {name: g[name][()] for name in g if name not in ("geometry", "topology")}
            data["y"] = g["geometry"][:, 0]
            data.update({k: float(v) for k, v in g.attrs.items() if k != "time"})
            out.append((key, data))
    return out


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


def emit(result: dict, as_json: bool, stream=None) -> None:
    """A command's summary on stdout: JSON, or ``key: value`` lines without the profiles."""
    stream = stream or sys.stdout
    result = clean(result)
    if as_json:
        stream.write(json.dumps(result, indent=2) + "\n")
    else:
        stream.write("".join(f"{key:>18}: {val}\n" for key, val in result.items()
                             if key != "profiles"))
    stream.flush()


# --- branches ---------------------------------------------------------------------------------
class BranchRecorder:
    """The consumer of :meth:`granflow_fem.chute.Chute.branch` items.

    ``add(item)`` returns the values of a point (its evaluate() values, plus growth_rate and
    stable when a ``growth`` function is given) or None for an event, which is kept in
    ``events``: a dict with kind ("fold", "max", "min", "asymptote", "end"), name, index (the
    point after which it lies), message and extrapolated values (ends), and the values there.

    Args:
        growth: X -> {"growth_rate": ..., "stable": ...} of a point (see :func:`branch_growth`).
        events, points: the state of an earlier run that is continued (``--resume``).

    Attributes:
        points: points added; last: the latest point (a continuation Point); end: the message
        of an end event, None while the branch goes on.
    """

    def __init__(self, growth: Callable[[np.ndarray], dict] | None = None,
                 events: list[dict] | None = None, points: int = 0) -> None:
        self.growth, self.events, self.points = growth, list(events or []), points
        self.last = None
        self.end: str | None = None

    def add(self, item) -> dict | None:
        from .continuation import Event

        if isinstance(item, Event):
            event = dict(kind=item.kind, name=item.name, index=self.points - 1,
                         **{k: float(x) for k, x in item.point.values.items()})
            if item.kind in ENDS:
                self.end = item.message or item.kind
                event.update(message=item.message, extrapolated=clean(dict(item.values)))
            self.events.append(event)
            return None
        values = {k: float(x) for k, x in item.values.items()}
        if self.growth:
            values.update(self.growth(item.X))
        self.points += 1
        self.last = item
        return values

    def of_kind(self, *kinds: str) -> list[dict]:
        return [e for e in self.events if e["kind"] in kinds]

    def folds(self, keys: Sequence[str]) -> list[dict]:
        """The folds: ``keys`` of each."""
        return [{k: e[k] for k in keys} for e in self.of_kind("fold")]

    def extrema(self, keys: Sequence[str], name: str = "mdot") -> list[dict]:
        """The located extrema of ``name``: kind ("max"/"min") and ``keys``."""
        return [{"kind": e["kind"], **{k: e[k] for k in keys}}
                for e in self.of_kind("max", "min") if e["name"] == name]


def branch_growth(chute, parameter: str = "depth", hold: str | None = None,
                  relax: float | None = None) -> Callable[[np.ndarray], dict]:
    """X -> growth_rate (rightmost Re sigma, unit sqrt(g cos theta/d)) and stable (1/0) of a
    point of ``chute``'s branch in ``parameter``: the closed chute (H fixed), or with ``relax``
    the fed chute of MODEL.md 5c with that relaxation length."""
    from .chute import PARAMETERS
    from .dynamics import ChuteFlow, growth_rate

    flow = ChuteFlow(chute.model, fed=relax is not None)
    if relax is not None:
        flow.set_feed(0.0, relax)
    system, _ = chute.system(PARAMETERS[parameter][0], hold or "depth")

    def growth(X: np.ndarray) -> dict:
        sigma = growth_rate(flow, system.set, X)
        return {"growth_rate": sigma, "stable": int(sigma < 0)}

    return growth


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
