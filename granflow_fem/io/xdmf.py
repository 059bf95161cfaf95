"""XDMF 3 + HDF5 series of 1-D profiles on one mesh, read alike by meshio, ParaView, pyvista, h5py.

Layout::

    series.xdmf   Domain / Grid "profiles" (Collection, Temporal) / Grid step_<i> (Uniform):
                  Time, Topology and Geometry (the shared mesh), one Attribute (Center="Node")
                  per profile and per step value
    series.h5     /mesh/geometry (n, 3)   float64, node j at (j, 0, 0)
                  /mesh/topology (n-1, 2) int64, the segments (j, j+1)
                  /step_<i>/<name> (n,)   float64, every profile and every step value
                  /step_<i> attributes    time and every step value

The geometry is a fixed reference coordinate, the node number j = 0 ... n-1 counted from the
plane, the same for every step; the physical depth y~ = y/d of each step (which moves with the
layer, and the mass coordinate xi too on a yield-fitted mesh) is the point field "y".  This is
what meshio needs: its ``TimeSeriesReader`` reads the points and cells of the first grid once
and only the Attributes of the others, so a series whose points moved from step to step would
come back with step 0's points for every step.  Every 1-D array of the profiles with as many
entries as ``profiles["y"]`` is point data (float64, so values round-trip exactly).  Plain
numbers (t~, depth, mdot*, hold-up, ...) are per-step values: an attribute of the step's HDF5
group and a constant point field of the same name, since meshio refuses Center="Grid"
attributes (ReadError).  A series is on one mesh: every step has the node count of the first.

Reading:
    meshio  ``meshio.xdmf.TimeSeriesReader(path)``: ``read_points_cells()`` once, then
            ``read_data(k)`` -> (t, point_data, cell_data) of step k ("y" is y~).
            ``meshio.read`` reads single meshes only (one Grid in the Domain): on any time
            series its XDMF reader raises ReadError, which ``meshio.read`` turns into an exit.
    ParaView  File > Open, then Xdmf3ReaderT, Xdmf3ReaderS or XDMF Reader (pvpython:
            ``XDMFReader``); the time steps are the Time values.  Plot Data with X Array "y"
            draws the profiles against y~; a Calculator with "Coordinate Results" and
            ``y*iHat`` moves the line to x = y~; a Python Annotation ``'%g' % mdot[0]`` shows
            a step value.  From pvpython name the .xdmf with a directory (./run.xdmf or an
            absolute path): the Xdmf3 readers glue a bare file name to the .h5's name.
    pyvista ``pv.XdmfReader(path)`` (time_values, set_active_time_value).
    h5py    the groups above; :func:`read_profile_series` returns every step's profiles.
DataItems name the HDF5 file by its bare name, which readers resolve next to the .xdmf.
"""

from __future__ import annotations

import math
import numbers
import shutil
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from ..core.errors import ParameterError
from ..core.files import atomic_open, atomic_paths, check_space, output_error



# HDF5 (h5py) crashes the process on a full disk: each write first checks for room for its
# data and this much per object (header, B-tree and heap blocks), in bytes
H5_OBJECT = 8192


# --- profile series ---------------------------------------------------------------------------
class ProfileSeries:
    """Write a series of 1-D profiles on one mesh to ``path`` (.xdmf) + .h5 (the layout above).

    Args:
        path: the .xdmf file; the data go to the .h5 file of the same name next to it.
        keep: None overwrites both files; a Time value continues an existing series, keeping
            its steps up to that time (a restart from a checkpoint at that time).

    Crash safety: the first files (an empty series, or the steps kept of the series continued)
    are made in a temporary folder next to ``path`` and renamed onto both names by the first
    ``write`` or by ``close`` (before, the files there are untouched; :meth:`discard` drops
    them).  Then the HDF5 file is opened, appended and closed within each ``write`` (after a
    check that the disk has room for the step), and the XDMF file is rewritten atomically: it
    names only steps whose data are in the HDF5 file.  After every ``write`` returns both files
    on disk are complete, so a run that dies keeps every step written so far, and a reader can
    open the series while it is still growing.  A step that cannot be written raises
    OutputError naming the file.

    Attributes:
        path, h5_path: the two files.
        keys: the Time values written so far.
        nodes: the node count of the series' mesh (None before the first step).
    """

    def __init__(self, path: Path | str, keep: float | None = None) -> None:
        self.path, self.h5_path = series_files(path)
        self.keys: list[float] = []
        self.nodes: int | None = None
        self._grids: list[ET.Element] = []
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._staged = atomic_paths([self.h5_path, self.path])
        self._h5, self._xdmf = self._staged.__enter__()
        try:
            if keep is not None and self.path.is_file() and self.h5_path.is_file():
                check_space(self.h5_path, self.h5_path.stat().st_size + H5_OBJECT)
                shutil.copyfile(self.h5_path, self._h5)
                self._continue(keep)
            else:
                check_space(self.h5_path, H5_OBJECT)
                with load_h5py().File(self._h5, "w"):
                    pass
            self._flush_xdmf()
        except BaseException as err:
            self._staged.__exit__(type(err), err, err.__traceback__)
            if isinstance(err, OSError):
                raise output_error(self.path, err) from None
            raise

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
        try:
            with load_h5py().File(self._h5, "a") as f:
                for name in list(f):
                    if name.startswith("step_") and int(name[5:]) >= len(self.keys):
                        del f[name]
                if not self.keys and "mesh" in f:
                    del f["mesh"]                    # no step kept: the next one sets the mesh
                if "mesh" in f:
                    self.nodes = len(f["mesh/geometry"])
        except OSError:
            raise ParameterError(f"--xdmf {self.path}: its HDF5 file {self.h5_path} is not "
                                 "readable (truncated or another format)") from None

    def _commit(self) -> None:
        """Rename the first files onto the series' names (once)."""
        if self._staged is not None:
            staged, self._staged = self._staged, None
            staged.__exit__(None, None, None)
            self._h5, self._xdmf = self.h5_path, self.path

    def discard(self) -> None:
        """Drop an uncommitted series (the files there are left as they were)."""
        if self._staged is not None:
            staged, self._staged = self._staged, None
            staged.__exit__(KeyboardInterrupt, None, None)
        self._closed = True

    # --- context manager --------------------------------------------------------------------
    def __enter__(self) -> "ProfileSeries":
        return self

    def __exit__(self, kind, *exc) -> None:
        self.close() if kind is None or self._staged is None else self.discard()

    def close(self) -> None:
        """Finish the series (every step is already on disk; further writes are refused)."""
        if not self._closed:
            self._commit()
            self._flush_xdmf()
            self._closed = True

    # --- writing ---------------------------------------------------------------------------
    def write(self, key: float, profiles: dict) -> None:
        """Add one step: the profiles at Time = ``key``.

        Args:
            key: the Time value of the step (a time, or a point number along a branch).
            profiles: a dict like :meth:`granflow_fem.discretize.model.ChuteModel.profiles`
                returns; it needs "y" (the depth coordinate y~, at least two nodes, as many as
                every earlier step).  Every other 1-D array of the same length is written as
                point data; numbers as per-step values.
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
        if self.nodes is not None and n != self.nodes:
            raise ValueError(f"{self.path}: a step of {n} nodes on a series of {self.nodes} "
                             "(a series is on one mesh; write another series)")
        fields = {}
        scalars = {}
        for name, value in profiles.items():
            if isinstance(value, numbers.Real) and not isinstance(value, bool):
                scalars[name] = float(value)
                continue
            arr = np.asarray(value)
            if arr.ndim == 1 and arr.size == n and np.issubdtype(arr.dtype, np.number):
                fields[name] = arr.astype(np.float64)

        self._commit()
        datasets = len(fields) + len(scalars) + 2
        check_space(self.h5_path, datasets * (8 * n + H5_OBJECT) + H5_OBJECT)
        step = len(self.keys)
        try:
            self._write_step(f"step_{step}", key, n, fields, scalars)
        except OSError as err:
            raise output_error(self.h5_path, err) from None
        self.nodes = n
        self._grids.append(self._grid(step, key, [*fields, *scalars]))
        self.keys.append(key)
        self._flush_xdmf()

    def _write_step(self, group: str, key: float, n: int, fields: dict, scalars: dict) -> None:
        """Append one step's group to the HDF5 file (and the mesh with the first step)."""
        with load_h5py().File(self._h5, "a") as f:
            if self.nodes is None:
                if "mesh" in f:                  # left over from an interrupted first write
                    del f["mesh"]
                geometry = np.zeros((n, 3))
                geometry[:, 0] = np.arange(n)
                f.create_dataset("mesh/geometry", data=geometry)
                f.create_dataset("mesh/topology", data=np.stack(
                    [np.arange(n - 1), np.arange(1, n)], axis=1).astype(np.int64))
            if group in f:                   # left over from an interrupted write
                del f[group]
            g = f.create_group(group)
            g.attrs["time"] = key
            for name, value in scalars.items():
                g.attrs[name] = value
                g.create_dataset(name, data=np.full(n, value))
            for name, arr in fields.items():
                g.create_dataset(name, data=arr)

    # --- XDMF ------------------------------------------------------------------------------
    def _item(self, parent: ET.Element, shape: tuple[int, ...], dataset: str,
              number_type: str = "Float", precision: int = 8) -> None:
        item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, shape)),
                             NumberType=number_type, Precision=str(precision), Format="HDF")
        item.text = f"{self.h5_path.name}:/{dataset}"

    def _grid(self, step: int, key: float, names: list[str]) -> ET.Element:
        n = self.nodes
        grid = ET.Element("Grid", Name=f"step_{step}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(key))
        topo = ET.SubElement(grid, "Topology", TopologyType="Polyline", NodesPerElement="2",
                             NumberOfElements=str(n - 1))
        self._item(topo, (n - 1, 2), "mesh/topology", "Int", 8)
        geo = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
        self._item(geo, (n, 3), "mesh/geometry")
        for name in names:
            att = ET.SubElement(grid, "Attribute", Name=name, AttributeType="Scalar",
                                Center="Node")
            self._item(att, (n,), f"step_{step}/{name}")
        return grid

    def _flush_xdmf(self) -> None:
        root = ET.Element("Xdmf", Version="3.0")
        domain = ET.SubElement(root, "Domain")
        collection = ET.SubElement(domain, "Grid", Name="profiles", GridType="Collection",
                                   CollectionType="Temporal")
        collection.extend(self._grids)
        ET.indent(root)
        with atomic_open(self._xdmf, "w") as f:
            f.write('<?xml version="1.0"?>\n')
            f.write(ET.tostring(root, encoding="unicode"))
            f.write("\n")


def series_files(path: Path | str) -> tuple[Path, Path]:
    """The .xdmf file (".xdmf" added to another suffix) and the .h5 file of a series."""
    path = Path(path)
    if path.suffix.lower() != ".xdmf":
        path = path.with_suffix(path.suffix + ".xdmf")
    return path, path.with_suffix(".h5")


def load_h5py():
    """The h5py module, imported only where a profile series is written or read (its import
    takes about 40 ms of every command's start-up otherwise)."""
    import h5py

    return h5py


def read_profile_series(path: Path | str) -> list[tuple[float, dict]]:
    """Read a series written by :class:`ProfileSeries`: [(key, {name: array, "y": ...}), ...].

    Uses h5py and the XDMF index only: each step's profiles (y~ among them) as arrays, its
    per-step values as floats.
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
            values = {k: float(v) for k, v in g.attrs.items() if k != "time"}
            data = {name: g[name][()] for name in g if name not in values}
            data.update(values)
            out.append((key, data))
    return out
