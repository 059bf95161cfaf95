"""Space-time output of a transient: one 2-D mesh over (t~, y~) that holds every profile field.

A run of the 1-D model gives a sequence of profiles, one per saved time t~, all on the same nodes
of the mass coordinate xi.  Stacking them gives a structured quadrilateral mesh whose points are
(t~, y~(xi, t~)) (y~ = y/d, the depth moves with the layer) and whose point data are the profile
fields (nu, u~, u*, T*, the normal stresses, ..., see ``ChuteModel.profiles``), plus t~ itself.
The mesh is written with meshio, so every format meshio writes works (the extension picks it:
.vtu, .xdmf, .vtk, ...), and pyvista renders it off-screen (``render_spacetime``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import meshio
import numpy as np

from ..core.files import atomic_paths, check_space

Frame = tuple[float, Mapping[str, np.ndarray]]
LABELS = {"nu": "volume fraction nu", "T": "T* (log scale)", "u": "u~",
          "u_star": "u* = u/sqrt(g h sin theta)"}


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


def render_spacetime(mesh: meshio.Mesh, png: Path | str, fields: Sequence[str] = ("nu", "T"),
                     title: str = "", size: tuple[int, int] = (1400, 1000)) -> Path:
    """Render fields of a space-time mesh over (t~, y~) with pyvista, off-screen, into a PNG.

    One panel per field, stacked; the time axis is stretched to the panel's width.  T* is shown
    on a log scale (it spans decades between the locked block and the shear layer).
    """
    import pyvista as pv
    from vtkmodules.vtkCommonCore import vtkLogger

    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)   # no warning without an X server
    grid = pv.from_meshio(mesh)
    t0, t1 = grid.points[:, 0].min(), grid.points[:, 0].max()
    y1 = grid.points[:, 1].max()
    width = 3.2 * y1                                         # panel aspect 3.2 : 1
    shown = grid.copy()
    shown.points[:, 0] = (grid.points[:, 0] - t0) / (t1 - t0) * width
    plotter = pv.Plotter(off_screen=True, shape=(len(fields), 1), window_size=size,
                         border=False)
    plotter.set_background("white")
    for row, name in enumerate(fields):
        plotter.subplot(row, 0)
        if row == 0 and title:
            plotter.add_text(title, position="upper_edge", font_size=11, color="black")
        plotter.add_mesh(shown, scalars=name, cmap="viridis", log_scale=(name == "T"),
                         show_scalar_bar=True, scalar_bar_args=dict(
                             title=LABELS.get(name, name), color="black", vertical=True,
                             position_x=0.9, position_y=0.15, height=0.7, width=0.05,
                             title_font_size=14, label_font_size=12, fmt="%.3g"))
        plotter.show_bounds(axes_ranges=[t0, t1, 0.0, y1, 0.0, 0.0], xtitle="t~",
                            ytitle="y~ = y/d", color="black", location="outer",
                            font_size=10, n_xlabels=6, n_ylabels=5, fmt="%.4g")
        plotter.view_xy()
        plotter.camera.zoom(1.6)
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_paths([png]) as (staged,):
            plotter.screenshot(str(staged))
    finally:
        plotter.close()
    return png
