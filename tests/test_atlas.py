"""Regime atlas (issue 13): curves of folds and extrema in two parameters, cusps, MPI sweeps.

The curves are checked against plain one-parameter continuation: the atlas points at a given
inclination must be the folds and extrema of the branch traced there (``SteadyStates.branch``, the
hold-up branch for the hold-up extrema), and each cusp must separate an inclination with a pair
of folds near it from one with none, with the pair closing up as the cusp is approached.  A
coarse mesh (40 cells) keeps this fast; the measured numbers at the default mesh are in
docs/atlas.md.
"""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from granflow_fem.chute.atlas import KINDS, Atlas, Curve
from granflow_fem.chute.atlas.cusps import classify
from granflow_fem.chute.sweep import CostlyEndFirst
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.app.main import main
from granflow_fem.solvers.continuation import Event
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

CELLS = 40
MPIEXEC = Path(sys.executable).parent / "mpiexec"


def _events(params, lower, upper, parameter="depth"):
    chute = SteadyStates(params, Discretization(cells=CELLS))
    return [e for e in chute.branch(lower, upper, parameter=parameter) if isinstance(e, Event)]


@pytest.fixture(scope="module")
def small():
    """The atlas of the Table 1 smooth plane over 14.8-15.2 deg, seeded at 15 deg."""
    atlas = Atlas(make_parameters("smooth", "frictional-collisional"),
                  Discretization(cells=CELLS), "theta", 14.8, 15.2, seeds=1)
    return atlas, atlas.run()


def test_curves_are_the_folds_and_extrema_of_the_branch(small) -> None:
    """At 15 and 14.8 deg the curves pass through the folds in h/d and the mdot* extrema of
    the branch from a thin layer, and through the folds of the hold-up branch (the hold-up
    extrema), to 1e-7 in h/d."""
    atlas, result = small
    assert sorted(c["kind"] for c in result["curves"]) == sorted(2 * KINDS)
    assert result["cusps"] == []
    assert all("leaves the range" in e["reason"] for e in result["ends"])
    for theta in (15.0, 14.8):
        params = make_parameters("smooth", "frictional-collisional", theta=theta)
        events = _events(params, 1.0, 30.0)
        expected = {"depth_fold": [e.point.values["depth"] for e in events if e.kind == "fold"],
                    "mdot_extremum": [e.point.values["depth"] for e in events
                                      if e.name == "mdot"],
                    "holdup_extremum": [e.point.values["depth"] for e in
                                        _events(params, 0.5, 12.0, parameter="holdup")
                                        if e.kind == "fold"]}
        found = {k: [] for k in KINDS}
        for curve in atlas.curves:
            found[curve.kind] += [s["depth"] for s in atlas.section(curve, theta)]
        for kind in KINDS:
            assert len(expected[kind]) == 2
            assert sorted(found[kind]) == pytest.approx(sorted(expected[kind]), rel=1e-7)


@pytest.fixture(scope="module")
def cusped():
    """e = 0.9133, 15.38-15.5 deg: the lower fold curve zig-zags through two cusps."""
    atlas = Atlas(make_parameters("smooth", "frictional-collisional", e=0.9133333333),
                  Discretization(cells=CELLS), "theta", 15.38, 15.5, seeds=1,
                  kinds=("depth_fold",))
    return atlas, atlas.run()


def test_cusps_are_verified_by_one_parameter_branches(cusped) -> None:
    """Each cusp: the branch at theta a little on one side has three folds within 0.6 of the
    cusp depth, on the other side one (a pair is born there); approaching the cusp the two
    fold depths of the pair close up like |theta - theta_c|^(3/2) (halving the distance
    divides the gap by 2^(3/2))."""
    atlas, result = cusped
    cusps = sorted(result["cusps"], key=lambda c: c["theta"])
    assert len(cusps) == 2 and all(c["kind"] == "depth_fold" for c in cusps)
    assert result["candidates"] == []
    assert [c["branch_counts"] for c in cusps] == [[1, 3], [3, 1]]    # at theta -+ 2e-3
    assert all(c["verified"] for c in cusps)
    # the fold gap of the pair on the branches at 2e-3 and 5e-4 from the cusp: 4^(3/2) = 8
    assert all(6.0 < c["closing"] < 10.5 for c in cusps), [c["closing"] for c in cusps]
    for cusp, side in zip(cusps, (1.0, -1.0)):        # the pair lies between the two cusps
        curve, _ = atlas.nearest(cusp)
        gaps = []
        for d in (1e-3, 5e-4, 2.5e-4):   # (Newton at fixed theta is singular at the cusp)
            depths = sorted(s["depth"] for s in atlas.section(curve, cusp["theta"] + side * d))
            gaps.append(min(np.diff(depths)))          # the pair: the two closest crossings
        ratios = [gaps[i] / gaps[i + 1] for i in range(2)]
        assert all(2.5 < r < 3.2 for r in ratios), ratios     # 2^(3/2) = 2.83 (measured 2.9)


def test_verification_rejects_points_that_are_not_cusps(cusped) -> None:
    """Regular points of the fold curves between the two cusps: at 2e-3 either side the
    branches have as many folds near them, or (a cusp within the offset) the pair does not
    close up like a cusp's."""
    atlas, result = cusped
    low, high = sorted(c["theta"] for c in result["cusps"])
    checked = []
    for curve in atlas.curves:
        inside = [p for p in curve.points if low + 1e-3 < p["theta"] < high - 1e-3]
        for point in inside[:: max(1, len(inside) // 2)][:2]:
            check = atlas.verify(point, curve.kind)
            assert check["verified"] is False, (point, check)
            checked.append(check["branch_counts"])
    assert len(checked) >= 3, checked


def test_turns_at_the_edge_of_the_window_are_candidates(cusped) -> None:
    """A turn whose counting window (h/d -+ 0.6, theta -+ 2e-3) reaches out of the atlas's
    h/d window or theta range is a candidate, unchecked: the states counted there are out of
    reach."""
    atlas, result = cusped
    cusp = result["cusps"][0]
    for moved, edge in ((dict(cusp, depth=atlas.depth_range[0] + 0.3), "window"),
                        (dict(cusp, theta=atlas.upper - 1e-3), "range")):
        row, reason = classify(atlas, atlas.curves, moved, cusp["kind"])
        assert reason.startswith(f"at the edge of the {edge}") and row is moved


def test_turns_among_corners_of_the_friction_law_are_candidates() -> None:
    """Smooth plane, 15.655-15.66 deg: the mdot* extremum curve near h/d 10.6 runs through
    corners of the inverse friction law and turns in theta between them.  The branches at
    theta -+ 2e-3 count as many extrema on either side of each turn, so none is a cusp:
    every turn is a candidate with the reason, one naming the corner at which the march out
    to its pair stalls (tangents turning by more than 8 deg).  A turn within the counting
    offset of the range's end is a candidate unchecked (the march may reach one at 15.6567
    deg, among the corners)."""
    atlas = Atlas(make_parameters("smooth", "frictional-collisional"),
                  Discretization(cells=CELLS), "theta", 15.655, 15.66, seeds=1,
                  kinds=("mdot_extremum",))
    result = atlas.run()
    assert result["cusps"] == [] and result["candidates"]
    checked = [c for c in result["candidates"] if "at the edge of the range" not in c["reason"]]
    assert checked and all(c["verified"] is False and "branch counts do not change by two: "
                           "[1, 1]" in c["reason"] for c in checked)
    assert any(c["reason"].startswith("corner of the friction law") and
               c["stall"]["tangent_jump"] > 8.0 for c in result["candidates"])


def test_atlas_command_writes_tables_and_map(tmp_path, capsys) -> None:
    out = tmp_path / "atlas"
    assert main(["atlas", "--from", "14.9", "--to", "15.1", "--cells", str(CELLS), "--seeds",
                 "1", "--kinds", "depth_fold", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [c["kind"] for c in result["curves"]] == ["depth_fold"] * 2
    point = result["curves"][0]["points"][0]
    assert set(point) == {"theta", "depth", "mdot", "holdup"}
    assert all(e["reason"] for e in result["ends"])
    assert result["table3"]["depth"] == pytest.approx(9.89)
    rows = list(csv.DictReader(open(out / "curves.csv")))
    assert len(rows) == sum(len(c["points"]) for c in result["curves"])
    assert len(list(csv.DictReader(open(out / "candidates.csv")))) == \
        len(result["candidates"])
    assert (out / "regime_map.png").stat().st_size > 10000
    assert main(["atlas", "--from", "15", "--to", "14", "--out", str(out)]) == 2
    assert main(["atlas", "--from", "14", "--to", "15", "--sweep", "e=0.9", "--out",
                 str(out)]) == 2
    assert "NAME=FROM:TO:COUNT" in capsys.readouterr().err


def _sweep(out: Path, ranks: int, *extra: str) -> dict:
    cmd = ["atlas", "--from", "14.9", "--to", "15.1", "--cells", str(CELLS), "--seeds", "1",
           "--kinds", "depth_fold", "--sweep", "e=0.9:0.91:3", "--out", str(out), "--json",
           *extra]
    granflow = [sys.executable, "-m", "granflow_fem"]
    run = subprocess.run([str(MPIEXEC), "-n", str(ranks), *granflow, *cmd] if ranks > 1
                         else granflow + cmd, capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def _curves(out: Path) -> list:
    return [json.loads(f.read_text())["curves"] for f in sorted((out / "tasks").glob("*.json"))]


@pytest.mark.verify       # three sweeps on MPI ranks; one sweep: test_reliable_answers
@pytest.mark.skipif(not MPIEXEC.exists(), reason="no mpiexec next to the interpreter")
def test_sweep_on_two_ranks_and_resume(tmp_path) -> None:
    """Two ranks share the tasks and give the one-rank results; a sweep with a task lost
    (killed before it was written) resumed with --resume gives them too, redoing that task
    only."""
    two = _sweep(tmp_path / "two", 2)
    one = _sweep(tmp_path / "one", 1)
    assert {t["rank"] for t in two["tasks"]} == {0, 1}
    assert _curves(tmp_path / "two") == _curves(tmp_path / "one")
    assert two["cusps"] == one["cusps"]
    shutil.copytree(tmp_path / "one", tmp_path / "cut")
    lost = sorted((tmp_path / "cut" / "tasks").glob("*.json"))[1]
    lost.unlink()
    kept = {f.name: f.stat().st_mtime_ns for f in (tmp_path / "cut" / "tasks").glob("*.json")}
    resumed = _sweep(tmp_path / "cut", 2, "--resume")
    assert _curves(tmp_path / "cut") == _curves(tmp_path / "one")
    assert resumed["cusps"] == one["cusps"]
    assert {f.name: f.stat().st_mtime_ns for f in (tmp_path / "cut" / "tasks").glob("*.json")
            if f.name in kept} == kept
    assert np.all(np.diff([t["value"] for t in resumed["tasks"]]) > 0)


def test_a_curve_traced_again_from_its_continuation_stops_where_it_meets_the_first() -> None:
    """A fold curve cut short (as by a failed refit or a corner) and a seed further along it:
    the curve traced from the seed goes on past the seed one way and, the other way, stops
    where it meets the cut curve instead of retracing it."""
    atlas = Atlas(make_parameters("smooth", "frictional-collisional"),
                  Discretization(cells=CELLS), "theta", 14.9, 15.1, seeds=1,
                  kinds=("depth_fold",))
    atlas.run()
    full = atlas.curves[0]
    n = len(full.points)
    start = atlas._solve_on(full, 3 * n // 4, full.points[3 * n // 4]["theta"])
    cut = n // 2
    atlas.curves[:] = [Curve(full.kind, full.points[:cut], [], full.ends[:1],
                             full.states[:cut], [], full.owners[:cut])]
    again = atlas.trace("depth_fold", start)
    met = [e for e in again.ends if e["reason"].startswith("runs into curve 0")]
    assert len(met) == 1 and len(again.ends) == 2
    # it stops within a step of the cut end, and its other end is the full curve's
    theta_cut = full.points[cut - 1]["theta"]
    steps = np.abs(np.diff([p["theta"] for p in full.points]))
    assert abs(met[0]["theta"] - theta_cut) <= 2 * steps.max()
    other = next(e for e in again.ends if e is not met[0])
    assert any(other["theta"] == pytest.approx(e["theta"], abs=1e-9) and
               other["depth"] == pytest.approx(e["depth"], rel=1e-6) for e in full.ends)


def _makespan(costs: list[float], ranks: int) -> tuple[float, list[int]]:
    """Simulated sweep: ``ranks`` workers take tasks (their costs) from a CostlyEndFirst queue
    driven by a simulated clock; the wall time and the order handed out."""
    now = [0.0]
    queue = CostlyEndFirst(list(range(len(costs))), clock=lambda: now[0])
    free = {r: 0.0 for r in range(ranks)}          # rank -> when it asks next
    order = []
    while free:
        rank = min(free, key=lambda r: (free[r], r))
        now[0] = free.pop(rank)
        task = queue.take(rank)
        if task is not None:
            order.append(task)
            free[rank] = now[0] + costs[task]
    return now[0], order


def test_sweep_tasks_go_out_longest_first() -> None:
    """Costs rising along the sweep (8 tasks, the last 24 s): after the two ends the tasks go
    out from the costly end, longest first, and 2 ranks finish within the cheapest task of
    the even split (36 s of 71; from both ends inwards it was 39 s); the same with the costly
    end first, and every task runs once."""
    costs = [5.0, 5.5, 6.0, 6.5, 7.0, 8.0, 9.0, 24.0]
    wall, order = _makespan(costs, 2)
    assert order == [0, 7, 6, 5, 4, 3, 2, 1]
    assert wall <= sum(costs) / 2 + min(costs) / 2 + 1e-12
    wall_rev, order_rev = _makespan(costs[::-1], 2)
    assert sorted(order_rev) == list(range(8)) and wall_rev == wall
    assert _makespan(costs, 1)[0] == sum(costs)


def test_curve_is_continued_across_corners_and_the_onset_of_frictional_stress() -> None:
    """Rough plane, hold-up extrema: near 19.37 deg the curve crosses the onset of the
    frictional stress (eq. 14, ~ max(nu - nu_min, 0)^2: nu at the base passes nu_min, and the
    Jacobian's derivative jumps there and at each quadrature point that passes it) and stalls
    at corners of the inverse friction law.  Continued across them, every curve runs from one
    end of the range to the other, the onset is crossed on the way (max nu - nu_min changes
    sign between two of its states), and both cusps pass the one-parameter check."""
    params = make_parameters("rough", "frictional-collisional")
    atlas = Atlas(params, Discretization(cells=CELLS), "theta", 19.2, 20.5, seeds=1,
                  kinds=("holdup_extremum",))
    result = atlas.run()
    assert all("leaves the range" in e["reason"] for e in result["ends"]), result["ends"]
    assert result["corners"] and all(c["verified"] for c in result["cusps"])
    m = atlas.chute.model
    curve, _ = atlas.nearest(result["corners"][0])
    excess = []
    for state in curve.states:
        atlas.curves_of[curve.kind].sys.set(state[0])
        excess.append(np.max(m.nu0 / (1.0 + np.exp(-m.w.x.array[m.dofs["z"]]))) - params.nu_min)
    assert min(excess) < 0.0 < max(excess)


@pytest.mark.parametrize("trap", ["runaway", "far", "undefined"])
def test_a_corrector_that_leaves_the_window_is_refused_and_the_curve_ends_with_the_reason(
        trap) -> None:
    """Past 15.1 deg every Newton correction of the fold curve is sent out of the window of
    states, as a diverging corrector went for MFIX's closure set (h/d 3e174; docs/closures.md):
    ``runaway`` to h/d 3e174 (the iterate's norm overflows, and a test of the correction
    relative to it passes), ``far`` to h/d 1e3 and theta -57 deg where Newton then stops
    (converged far out), ``undefined`` the same with the window unchecked (the values there
    are a math domain error, tan(theta) < 0).  No such point is accepted: the steps are refused
    and shortened until the curve stops short of 15.1 deg with the refusal in its end's
    reason; its other end is the range's."""
    atlas = Atlas(make_parameters("smooth", "frictional-collisional"),
                  Discretization(cells=20), "theta", 14.8, 15.2, seeds=1,
                  kinds=("depth_fold",))
    seeds, failure = atlas.seeds_at(15.0)
    assert failure is None
    start = atlas._start("depth_fold", next(p for k, p in seeds if k == "depth_fold"), 15.0)
    cont = atlas.curves_of["depth_fold"]
    system = cont.sys
    solve_linear = system.solve_linear
    depth = 3e174 if trap == "runaway" else 1e3

    def trapped(rhs, transpose=False):
        Y = system.get()                      # the iterate whose correction is asked for
        if not np.any(rhs[:-1]):              # a tangent's solve (right side e_last)
            return solve_linear(rhs, transpose)
        if Y[-2] > 100.0:                     # out there: Newton stops
            return np.zeros_like(Y)
        if Y[-1] / atlas.scale > 15.1:
            out = Y.copy()
            out[-2], out[-1] = depth, -1.0    # theta -1 rad
            return out - Y
        return solve_linear(rhs, transpose)

    system.solve_linear = trapped
    if trap == "undefined":
        cont.admissible = None
    curve = atlas.trace("depth_fold", start)
    theta = [p["theta"] for p in curve.points]
    assert max(theta) < 15.1 and min(theta) == pytest.approx(14.8, abs=1e-9)
    assert all(1.0 < p["depth"] < 40.0 for p in curve.points)
    ends = sorted(e["reason"] for e in curve.ends)
    assert "leaves the range" in ends[1]
    why = {"runaway": "extended Newton did not converge",
           "far": "corrector refused: h/d = 1e+03 is far outside the window [1, 40]",
           "undefined": "corrector refused: its values cannot be evaluated there (math domain "
                        "error)"}[trap]
    assert ends[0].startswith("continuation stalled") and why in ends[0]
    assert max(theta) > 15.1 - 1e-3
