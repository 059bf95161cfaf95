"""Vertices on the yield surfaces of the locked parts (ChuteModel ``yield_vertices``).

On a fixed mesh the kink of the shear rate at a yield surface crosses quadrature points as the
state moves, so the discrete steady states are only piecewise smooth in the parameters: the
slope of mdot*(h/d) jumps, and mdot* converges irregularly.  With a vertex on each yield
surface (its position an unknown closed by S = N_f sin(phi) there) they are smooth and converge
at the order of the elements.  Deep layers at 15 deg (h/d 30: a thin shear layer under a locked
plug) show both; the cusps of the atlas use it for their mesh check.
"""

import json
import math

import numpy as np
import pytest

from granflow_fem.chute.atlas import Atlas, Curve
from granflow_fem.chute.refine import fitted
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.app.main import main
from granflow_fem.discretize.model import ChuteModel, Discretization
from granflow_fem.core.parameters import make_parameters

PARAMS = make_parameters("smooth", "frictional-collisional")
DEPTH = 30.0


def _solved(cells: int, fit: bool) -> SteadyStates:
    chute = SteadyStates(PARAMS, Discretization(cells=cells))
    chute.solve("depth", DEPTH)
    if fit:
        chute = fitted(chute)
        sys_, cont = chute.system("depth")
        cont.solve_at(sys_.get(), DEPTH)
    return chute


def _mdot(chute: SteadyStates) -> float:
    return chute.model.evaluate()["mdot"]


def test_fitted_vertex_sits_on_the_yield_surface():
    chute = _solved(100, fit=True)
    m = chute.model
    assert len(m.yield_vertices) == 1
    prof = m.profiles()
    k = 2 * m.yield_vertices[0]               # P2: the vertex's node among the nodes of u~
    xi_Y = m.scalar("xi_yield0")
    assert prof["xi"][k] == pytest.approx(xi_Y, abs=1e-15)
    excess = prof["shear_stress"] - prof["normal_stress_frictional"] * math.sin(m.scalar("phi"))
    assert np.all(excess[:k] > 0) and np.all(excess[k + 1:] < 0)   # shear layer, locked plug
    # the map keeps the mass coordinate: int dxi = 1, and the depth is the one asked for
    assert m.evaluate()["depth"] == pytest.approx(DEPTH, rel=1e-12)


@pytest.mark.verify       # 200-1600 cells; the fitted vertex, the smooth branch: the tests above
def test_fitted_mesh_converges_at_order_three_to_the_same_limit():
    cells = (200, 400, 800, 1600)
    fitted = {n: _mdot(_solved(n, fit=True)) for n in cells}
    changes = np.array([fitted[a] - fitted[b] for a, b in zip(cells, cells[1:])])
    orders = np.log2(changes[:-1] / changes[1:])      # measured: 3.3, 2.9 (one sign: regular)
    assert np.all((orders > 2.7) & (orders < 3.5)), orders       # P2: mdot* at order 3
    # the same limit as the plain mesh (a discretization, not a model, change): 1600 cells of
    # either agree within their errors there (plain: 7e-8 against 3200 cells)
    assert _mdot(_solved(1600, fit=False)) == pytest.approx(fitted[1600], rel=1e-7)


def test_fitted_branch_is_smooth_where_the_plain_one_has_slope_jumps():
    depths = np.linspace(29.5, 30.5, 51)
    spread = {}
    for fit in (False, True):
        chute = _solved(200, fit)
        sys_, cont = chute.system("depth")
        X, mdot = sys_.get(), []
        for d in depths:
            X = cont.solve_at(X, d).X
            mdot.append(_mdot(chute))
        curvature = np.diff(mdot, 2) / (depths[1] - depths[0]) ** 2
        spread[fit] = curvature.max() / curvature.min()
    assert spread[False] > 3.0               # kinks: slope jumps where a quadrature point crosses
    assert spread[True] < 1.1                # smooth


def test_yield_vertices_are_checked():
    with pytest.raises(ValueError, match="interior"):
        ChuteModel(PARAMS, Discretization(cells=10), yield_vertices=(0,))
    with pytest.raises(ValueError, match="increasing"):
        ChuteModel(PARAMS, Discretization(cells=10), yield_vertices=(5, 3))
    thin = SteadyStates(PARAMS, Discretization(cells=40))
    thin.solve("depth", 3.0)                 # a thin layer shears throughout
    with pytest.raises(ValueError, match="yield surface"):
        fitted(thin)


@pytest.mark.verify       # atlas --mesh-check at 40 and 80 cells; the fitted vertex: above
def test_cusp_mesh_check_converges(tmp_path, capsys):
    """The two cusps of the fold curve at e = 0.9133 (docs/atlas.md), located again on fitted
    meshes (``atlas --mesh-check``): the change N -> 2N falls with N in h/d and in theta
    (measured from 40/80 to 80/160: 8.1 and 8.1 times at 15.438 deg, the order 3 of mdot*; 2.4
    and 1.9 times at 15.447 deg, still pre-asymptotic: against 400 cells its errors fall 11-14
    times from 80 to 160)."""
    args = ["atlas", "--e", "0.9133", "--from", "15.42", "--to", "15.46", "--seeds", "1",
            "--kinds", "depth_fold", "--cells", "40", "--out", str(tmp_path), "--json"]
    checks = {}
    for cells in (40, 80):
        assert main(args + ["--mesh-check", str(cells)]) == 0
        cusps = json.loads(capsys.readouterr().out)["cusps"]
        assert len(cusps) == 2
        checks[cells] = [c["mesh_check"] for c in cusps]
    for a, b in zip(checks[40], checks[80]):
        assert a["fitted"] and b["fitted"] and b["cells"] == [80, 160]
        assert a["theta"][1] == b["theta"][0]            # 80 cells, the same cusp both times
        for key in ("theta", "depth"):
            assert a["change"][key] == abs(a[key][0] - a[key][1]) / abs(a[key][1])
            assert b["change"][key] < a["change"][key] / 1.5, (key, a, b)
    assert main(args + ["--mesh-check", "2"]) == 2
    assert "--mesh-check" in capsys.readouterr().err


@pytest.mark.verify       # two atlases; cusps verified: test_atlas, a fitted branch: above
def test_fitted_cusps_are_verified_on_the_plain_mesh(tmp_path, capsys):
    """A cusp found on a fitted stretch of a curve is verified on one-parameter branches of
    the plain mesh: at e = 0.9133 (40 cells) the branches on the fitted mesh pass where the
    plug between two yield surfaces vanishes and counted 5 folds against 1 at 15.4468 deg;
    carried to the plain mesh they count the pair that the plain atlas counts, 3 against 1,
    and both cusps are verified, at the plain atlas's inclinations to within the mesh error."""
    args = ["atlas", "--e", "0.9133", "--from", "15.42", "--to", "15.46", "--seeds", "1",
            "--kinds", "depth_fold", "--cells", "40", "--json"]
    found = {}
    for fit in (False, True):
        assert main(args + ["--out", str(tmp_path / str(fit))] + ["--fit"] * fit) == 0
        found[fit] = json.loads(capsys.readouterr().out)["cusps"]
    assert len(found[True]) == len(found[False]) == 2
    for plain, on_fit in zip(found[False], found[True]):
        assert on_fit["verified"] and plain["verified"]
        assert on_fit["verify_mesh"] == plain["verify_mesh"] == "plain"
        assert on_fit["branch_counts"] == plain["branch_counts"]
        assert sorted(on_fit["branch_counts"]) == [1, 3]
        assert on_fit["theta"] == pytest.approx(plain["theta"], abs=1e-5)


def _lower_extremum(fit: bool) -> tuple[Atlas, Curve]:
    atlas = Atlas(PARAMS, Discretization(cells=60), "theta", 13.55, 13.9, seeds=1,
                  kinds=("mdot_extremum",), fit=fit)
    atlas.run()
    return atlas, min(atlas.curves, key=lambda c: min(p["depth"] for p in c.points))


@pytest.mark.verify       # two atlases; a fitted branch: test_fitted_branch_is_smooth (above)
def test_fitted_atlas_traces_through_the_run_of_corners():
    """The lower mdot* extremum curve near 13.7 deg (h/d 1.6-2.0: a locked layer at the plane
    under a shearing one, docs/atlas.md): on the plain mesh the yield surface crossing
    quadrature points makes a run of corners in which the march creeps (40 steps for 0.1 of
    arclength) and stops after 0.05 deg; fitted, the curve is smooth and crosses the whole
    range in a few steps (24 against 82), through the same points."""
    plain, creeping = _lower_extremum(False)
    assert all("creeps" in e["reason"] for e in creeping.ends)
    fitted, smooth = _lower_extremum(True)
    assert all("leaves the range" in e["reason"] for e in smooth.ends)
    assert len(smooth.points) < len(creeping.points) / 3 and not smooth.corners
    # fitted while the plane's locked layer lasts; where it vanishes (13.864 deg, h/d 1.95)
    # the curve goes on on the plain mesh
    fit = [bool(o.chute.model.yield_vertices) for o in smooth.owners]
    thetas = [p["theta"] for p in smooth.points]
    assert all(f for f, t in zip(fit, thetas) if t < 13.85) and not fit[-1]
    theta = 13.72                          # inside the plain curve's reach
    a, b = plain.section(creeping, theta), fitted.section(smooth, theta)
    assert len(a) == len(b) == 1
    assert b[0]["depth"] == pytest.approx(a[0]["depth"], rel=2e-3)   # the 60-cell mesh error
