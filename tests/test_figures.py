"""granflow_fem.figures: the plotting pieces, on a synthetic S-shaped branch (no solves), against
what was put in: the stable and unstable runs of its mask (dashed where unstable), the marks,
arrows and labels drawn where the branch puts them, and the CSV, PNG and XDMF marks series
reading back the branch's own values (to 1e-11)."""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from granflow_fem.chute.branch import Branch, Mark
from granflow_fem.io import figures
from granflow_fem.io.xdmf import read_profile_series


def synthetic_branch() -> Branch:
    s = np.linspace(0.0, 1.0, 41)
    depth = 1.0 + 20 * s - 8 * np.sin(2 * np.pi * s) * (s < 0.5)     # folds back and forth
    values = {k: np.linspace(0.1, 1.0, s.size) for k in figures.BRANCH_COLUMNS}
    values.update(depth=depth, mdot=10 * s**1.5)
    xi = np.linspace(0.0, 1.0, 9)
    marks = []
    for n, i in enumerate((5, 20, 35), start=1):
        prof = dict(xi=xi, y_over_h=xi, y=xi * depth[i], nu=0.5 - 0.1 * xi, u_star=1 + xi,
                    T=0.2 * np.exp(-xi), normal_stress_collisional=1 - xi,
                    normal_stress_frictional=0.5 * (1 - xi))
        marks.append(Mark(n, {k: float(v[i]) for k, v in values.items()}, prof))
    return Branch(values, np.full(s.size, 3), [], marks, "left the range")


def test_runs_split_the_stable_mask() -> None:
    mask = np.array([True, True, False, False, False, True])
    assert figures._runs(mask) == [(0, 2), (2, 5), (5, 6)]
    assert figures._runs(np.array([False])) == [(0, 1)]


def test_unstable_parts_dashed() -> None:
    b = synthetic_branch()
    stable = np.ones(len(b), bool)
    stable[10:25] = False
    fig = Figure()
    ax = fig.subplots()
    figures.plot_branch(ax, b.depth, b.mdot, stable=stable, marks=b.marks, label="FC")
    styles = [line.get_linestyle() for line in ax.lines if len(line.get_xdata()) > 1]
    assert styles == ["-", "--", "-"]
    labels = [t.get_text() for t in ax.legend().get_texts()]
    assert labels == ["FC", "FC, unstable (H fixed)"]
    dashed = next(line for line in ax.lines if line.get_linestyle() == "--")
    assert len(dashed.get_xdata()) == 16                 # joined to the point before the run
    assert [t.get_text() for t in ax.texts] == ["1", "2", "3"]
    assert ax.get_xlim()[0] == 0.0 and ax.get_xlim()[1] >= b.depth.max()


def test_branch_figure_and_files(tmp_path: Path) -> None:
    b = synthetic_branch()
    fig = figures.branch_figure(b, "synthetic", zoom=(2.0, 8.0, 0.0, 3.0))
    assert len(fig.axes) >= 4
    png = figures.save(fig, tmp_path / "b.png")
    assert png.stat().st_size > 1000

    figures.write_branch_csv(tmp_path / "b.csv", b,
                             extra={"stable": np.arange(len(b)) % 2 == 0})
    back = figures.read_branch_csv(tmp_path / "b.csv")
    np.testing.assert_allclose(back["depth"], b.depth, rtol=1e-11)
    assert back["stable"].dtype == bool and back["stable"][0] and not back["stable"][1]

    csv_path, xdmf = figures.write_marks(tmp_path / "marks", b)
    steps = read_profile_series(xdmf)
    assert [k for k, _ in steps] == [1.0, 2.0, 3.0]
    np.testing.assert_array_equal(steps[1][1]["T"], b.marks[1].profiles["T"])
    assert steps[2][1]["depth"] == b.marks[2].values["depth"]
    assert len(csv_path.read_text().splitlines()) == 4


def test_feed_jumps_arrows_and_arc_labels() -> None:
    """Fig 7a under feed control: an arrow at fixed mdot* from the maximum up to the deep arc
    and one from the minimum down to the shallow arc, the three arcs named, the corners 1-4."""
    from matplotlib.patches import FancyArrowPatch
    from matplotlib.text import Annotation

    s = np.linspace(0.0, 1.0, 201)
    depth, mdot = 1.0 + 10 * s, 6 * s + 2 * np.sin(2 * np.pi * s)    # rises, falls, rises
    top, bottom = figures._arcs(mdot)
    peak, trough = (depth[top], mdot[top]), (depth[bottom], mdot[bottom])
    for transpose in (False, True):
        fig = Figure()
        ax = fig.subplots()
        figures.plot_branch(ax, depth, mdot, stable=(s < s[top]) | (s > s[bottom]),
                            transpose=transpose)
        arrows = figures.plot_feed_jumps(ax, depth, mdot, peak, trough, transpose=transpose)
        drawn = [a for a in ax.texts if isinstance(a, Annotation) and a.arrow_patch is not None]
        assert drawn == arrows and len(arrows) == 2
        assert all(isinstance(a.arrow_patch, FancyArrowPatch) for a in arrows)
        m = 0 if transpose else 1                  # the mdot* coordinate of a point
        for arrow, (d, level), upward in zip(arrows, (peak, trough), (True, False)):
            start, end = arrow.xyann, arrow.xy     # tail and head in data coordinates
            assert start[m] == end[m] == level     # a jump at fixed feed
            assert (end[1 - m] > d) == upward and start[1 - m] == d
        texts = [t.get_text() for t in ax.texts]
        assert {"stable shallow arc", "unstable middle arc", "stable deep (locked) arc",
                "1", "2", "3", "4"} <= set(texts)
    with pytest.raises(ValueError, match="no S"):
        figures.plot_feed_jumps(ax, depth, depth, peak, trough)


def test_marginal_points_are_neither_stable_nor_unstable(tmp_path: Path) -> None:
    """A branch CSV's stable column holds 1, 0 or "marginal" (the growth rate's sign not
    resolved): read back as stable and marginal masks, a marginal point in neither the stable
    nor the unstable set; drawn dotted with open diamonds and its own legend entry, and the
    stability changes counted between resolved points only."""
    b = synthetic_branch()
    growth = np.where(np.arange(len(b)) < 20, -1.0, 1.0)
    growth[19:22] = 1e-12                      # at the change: unresolved
    b.values.update(growth_rate=growth, marginal=np.abs(growth) < 1e-9)
    assert b.verdicts[18:23] == [1, "marginal", "marginal", "marginal", 0]
    assert not (b.stable[19:22].any() or b.marginal[:19].any() or b.marginal[22:].any())
    changes = b.stability_changes()
    assert [c["growth_rate"] for c in changes] == [(-1.0, 1.0)]
    figures.write_branch_csv(tmp_path / "b.csv", b, extra={"stable": b.verdicts})
    back = figures.read_branch_csv(tmp_path / "b.csv")
    np.testing.assert_array_equal(back["stable"], b.stable)
    np.testing.assert_array_equal(back["marginal"], b.marginal)
    fig = Figure()
    ax = fig.subplots()
    figures.plot_branch(ax, b.depth, b.mdot, stable=back["stable"], marginal=back["marginal"],
                        label="FC")
    styles = [line.get_linestyle() for line in ax.lines if len(line.get_xdata()) > 1]
    assert styles == ["-", ":", "--", "None"]           # the last: the diamonds
    diamonds = ax.lines[-1]
    assert diamonds.get_marker() == "D" and len(diamonds.get_xdata()) == 3
    labels = [t.get_text() for t in ax.legend().get_texts()]
    assert labels == ["FC", "FC, marginal", "FC, unstable (H fixed)"]
    (tmp_path / "bad.csv").write_text("depth,stable\n1,1\n2,maybe\n")
    with pytest.raises(ValueError, match="maybe"):
        figures.read_branch_csv(tmp_path / "bad.csv")
