"""Space-time output of a transient: one 2-D mesh over (t~, y~) that holds every profile field.

A run of the 1-D model gives a sequence of profiles, one per saved time t~, all on the same nodes
of the mass coordinate xi.  Stacking them gives a structured quadrilateral mesh whose points are
(t~, y~(xi, t~)) (y~ = y/d, the depth moves with the layer) and whose point data are the profile
fields (nu, u~, u*, T*, the normal stresses, ..., see ``ChuteModel.profiles``), plus t~ itself.
The mesh is written with meshio, so every format meshio writes works (the extension picks it:
.vtu, .xdmf, .vtk, ...), and ParaView or pyvista open it; ``render_spacetime`` draws it with
matplotlib at the paper's printed size.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import meshio
import numpy as np
from matplotlib import rc_context
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from ..core.files import atomic_paths, check_space

Frame = tuple[float, Mapping[str, np.ndarray]]
LABELS = {"nu": r"solids volume fraction $\nu$", "T": r"$T^* = T/(g d\cos\theta)$",
          "u": r"$\tilde u = u/(g d\cos\theta)^{1/2}$",
          "u_star": r"$u^* = u/(g h\sin\theta)^{1/2}$"}
LOG_DECADES = 2.0      # a time axis spanning more decades than this is logarithmic
WIDTH_IN, FONT_PT = 6.5, 10     # the printed width of a figure and its text


def check_format(path: Path | str) -> None:
    """Raise ValueError unless meshio writes a format for the file's extension."""
    suffix = Path(path).suffix.lower()
    if suffix not in meshio.extension_to_filetypes:
        raise ValueError(f"{path}: meshio writes no format for the extension '{suffix}' "
                         "(use e.g. .vtu, .xdmf or .vtk)")


def spacetime_mesh(frames: Iterable[Frame]) -> meshio.Mesh:
    """The (t~, y~) mesh of a sequence of (t~, profiles) pairs in increasing time.

    Point (k, j) is node j (ordered in xi, from the plane) of frame k, at (t_k, y_j(t_k), 0); the
    cells are the quadrilaterals between consecutive frames and nodes.  Every array of the
    profiles with one value per node becomes point data; "t" is added.
    """
    kept: list[Frame] = []
    for t, profiles in frames:             # a frame at the time of the one before replaces it
        if kept and t < kept[-1][0]:
            raise ValueError(f"the frames' times must increase ({t} after {kept[-1][0]})")
        if kept and t == kept[-1][0]:
            kept.pop()
        kept.append((float(t), profiles))
    frames = kept
    if len(frames) < 2:
        raise ValueError(f"a space-time mesh needs at least two times ({len(frames)} given)")
    times = np.array([t for t, _ in frames])
    nodes = len(frames[0][1]["y"])
    names = [k for k, v in frames[0][1].items() if np.shape(v) == (nodes,)]
    if any(len(p["y"]) != nodes for _, p in frames):
        raise ValueError("every frame must have the same nodes")
    data = {k: np.concatenate([np.asarray(p[k], dtype=float) for _, p in frames]) for k in names}
    data["t"] = np.repeat(times, nodes)
    points = np.column_stack([data["t"], data["y"], np.zeros_like(data["t"])])
    k, j = np.meshgrid(np.arange(len(frames) - 1), np.arange(nodes - 1), indexing="ij")
    first = (k * nodes + j).ravel()
    quads = np.column_stack([first, first + nodes, first + nodes + 1, first + 1])
    return meshio.Mesh(points, [("quad", quads)], point_data=data)


def spacetime_files(path: Path | str) -> list[Path]:
    """The files meshio writes for ``path``: an XDMF file's data go to the .h5 file of its
    name (listed first, the .xdmf that names it last)."""
    path = Path(path)
    return [path.with_suffix(".h5"), path] if path.suffix.lower() in (".xdmf", ".xmf") \
        else [path]


def write_spacetime(path: Path | str, frames: Iterable[Frame]) -> meshio.Mesh:
    """Write the space-time mesh of the frames to path (format from the extension), atomically
    with its companion files; return it."""
    check_format(path)
    mesh = spacetime_mesh(frames)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    data = [mesh.points, *(c.data for c in mesh.cells), *mesh.point_data.values()]
    check_space(path, 2 * sum(np.asarray(a).nbytes for a in data))  # HDF5 crashes when full
    with atomic_paths(spacetime_files(path)) as staged:
        meshio.write(staged[-1], mesh)
    return mesh


def log_time(times: np.ndarray) -> bool:
    """Whether a time axis over ``times`` is drawn on a log scale: when the positive times span
    more than LOG_DECADES decades (a run from rest, its first steps tiny)."""
    positive = np.asarray(times)[np.asarray(times) > 0]
    return len(positive) > 1 and np.log10(positive.max() / positive.min()) > LOG_DECADES


def spacetime_figure(mesh: meshio.Mesh, fields: Sequence[str] = ("nu", "T"), title: str = "",
                     size: tuple[int, int] = (1400, 1000)) -> Figure:
    """The fields of a space-time mesh over (t~, y~), one panel per field, stacked.

    The figure is 6.5 in wide (the paper's printed width) with 10 pt text, ``size`` pixels at
    the resolution it is saved with (:func:`render_spacetime`); the colours are interpolated
    between the mesh points (Gouraud).  The t~ axis is logarithmic when the run spans more
    than LOG_DECADES decades (:func:`log_time`), the frame at t~ = 0 then drawn at the first
    positive time; T* has a log colour scale (it spans decades between the locked block and the
    shear layer).
    """
    times = np.unique(mesh.point_data["t"])
    frames = len(times)
    t = mesh.points[:, 0].reshape(frames, -1)          # frame-major (spacetime_mesh)
    y = mesh.points[:, 1].reshape(frames, -1)
    log = log_time(times)
    if log:
        t = np.maximum(t, times[times > 0][0])
    with rc_context({"font.size": FONT_PT}):   # the text sizes are fixed as it is drawn
        fig = Figure(figsize=(WIDTH_IN, WIDTH_IN * size[1] / size[0]), layout="constrained")
        axes = fig.subplots(len(fields), 1, sharex=True, squeeze=False)[:, 0]
        for ax, name in zip(axes, fields):
            value = np.asarray(mesh.point_data[name], float).reshape(frames, -1)
            norm = LogNorm() if name == "T" else None
            mesh_plot = ax.pcolormesh(t, y, value, shading="gouraud", cmap="viridis", norm=norm,
                                      rasterized=True)
            fig.colorbar(mesh_plot, ax=ax, label=LABELS.get(name, name), pad=0.02)
            ax.set_ylabel(r"$\tilde y = y/d$")
            ax.set_ylim(0.0, y.max() * 1.02)
            if log:
                ax.set_xscale("log")
            ax.set_xlim(t.min(), t.max())
        axes[-1].set_xlabel(r"$\tilde t = t\,(g\cos\theta/d)^{1/2}$"
                            + (" (log scale)" if log else ""))
        if title:
            fig.suptitle(title, fontsize=FONT_PT + 1)
    return fig


def render_spacetime(mesh: meshio.Mesh, png: Path | str, fields: Sequence[str] = ("nu", "T"),
                     title: str = "", size: tuple[int, int] = (1400, 1000)) -> Path:
    """Draw :func:`spacetime_figure` into a PNG of ``size`` pixels (matplotlib, no display)."""
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    with atomic_paths([png]) as (staged,):
        spacetime_figure(mesh, fields, title, size).savefig(staged, dpi=size[0] / WIDTH_IN)
    return png
