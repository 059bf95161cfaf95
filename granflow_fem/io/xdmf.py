"""XDMF 3 + HDF5 series of 1-D profiles, one line mesh per step (ParaView, meshio, h5py).

Layout::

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

import math
import numbers
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from ..core.errors import ParameterError
from ..core.files import atomic_open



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
