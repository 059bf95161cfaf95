"""The cold start of SteadyStates.solve: states past folds and in thin layers are found, distinct
states are distinct, and where there is none the reason is what a transient run does (issue 10, items
1, 2 and 9)."""

from __future__ import annotations

import numpy as np
import pytest

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.core.errors import NoSteadyState
from granflow_fem.chute.transient import Transient
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

COARSE = Discretization(cells=60)


def chute(plane: str = "smooth", disc: Discretization = Discretization(), **over) -> SteadyStates:
    return SteadyStates(make_parameters(plane, None, "cgs", **over), disc)


def steady_residual(c: SteadyStates) -> float:
    """Max-norm of the discrete steady equations (A1-A6 and the closures) at the solved state."""
    sys_, _ = c.system("depth")
    return float(np.max(np.abs(sys_.residual(sys_.get())[:-1])))


def released(c: SteadyStates, H: float, t_final: float = 1e4) -> tuple[bool, dict, float]:
    """A transient run from rest at hold-up H on the chute's model: steady?, the final values
    and the largest mdot* met on the way."""
    flow = Transient(c.model)
    flow.rest(H)
    peak = [0.0]
    res = flow.run(t_final=t_final, until_steady=True,
                   on_step=lambda _: peak.__setitem__(0, max(peak[0], c.model.evaluate()["mdot"])))
    return res.steady, c.model.evaluate(), peak[0]


def test_state_at_the_depth_of_a_holdup_solve():
    """Rough plane, 28 deg: the state found at H = 0.3 is found again at its depth (it sits
    below the thin layer's depth, past the thin-layer start) and at h/d 5 in between."""
    c = chute("rough", theta=28.0)
    by_H = c.solve("H", 0.3).values
    by_depth = c.solve("depth", by_H["depth"]).values
    assert by_H["depth"] == pytest.approx(3.48799, abs=1e-5)       # issue 10's value
    assert by_depth["holdup"] == pytest.approx(0.3, rel=1e-9)
    assert by_depth["mdot"] == pytest.approx(by_H["mdot"], rel=1e-9)
    five = c.solve("depth", 5.0).values
    assert five["depth"] == pytest.approx(5.0, rel=1e-12)
    assert by_H["holdup"] < five["holdup"] < 0.5
    assert steady_residual(c) < 1e-8


@pytest.mark.parametrize("parameter, target", [("depth", 0.5), ("depth", 0.1), ("H", 0.05)])
def test_thin_layers(parameter, target):
    c = chute()
    v = c.solve(parameter, target).values
    assert v["depth" if parameter == "depth" else "holdup"] == pytest.approx(target, rel=1e-9)
    assert 0 < v["holdup"] < v["depth"] and v["mdot"] > 0
    assert steady_residual(c) < 1e-8


def test_thin_layer_is_where_the_transient_settles():
    """issue 10: `transient --holdup 0.15 --until-steady` settles at h/d 0.564; the steady
    solve at H = 0.15 returns that state (same mesh)."""
    c = chute(disc=COARSE)
    v = c.solve("H", 0.15).values
    steady, w, _ = released(chute(disc=COARSE), 0.15)
    assert steady
    assert w["depth"] == pytest.approx(0.564, abs=1e-3)
    assert v["depth"] == pytest.approx(w["depth"], rel=1e-6)
    assert v["mdot"] == pytest.approx(w["mdot"], rel=1e-6)


def test_depth_branch_into_thin_layers():
    """`branch --from 0.1 --to 2` runs through (no sqrt of a negative depth)."""
    c = chute(disc=COARSE)
    depths = [p.values["depth"] for p in c.branch(0.1, 2.0) if hasattr(p, "X")]
    assert depths[0] == pytest.approx(0.1, rel=1e-9) and depths[-1] > 2.0


def test_three_distinct_states_at_one_holdup():
    """Smooth plane, 15 deg, H = 3.3 lies between the hold-up folds: three states, each listed
    once, and near mdot* 5.9 the shallow (fast) one h/d 6.75, mdot* 5.85 (issue 10, item 2)."""
    c = chute()
    sol = c.solve("H", 3.3, near_mdot=5.9)
    mdots = sorted(s["mdot"] for s in sol.candidates)
    assert len(mdots) == 3 and np.min(np.diff(mdots)) > 0.5
    assert sol.values["depth"] == pytest.approx(6.754, abs=2e-3)
    assert sol.values["mdot"] == pytest.approx(5.854, abs=2e-3)
    assert sol.values["mdot"] == pytest.approx(mdots[-1], rel=1e-9)
    for s in sol.candidates:              # each a state at H = 3.3: found again at its depth
        again = c.solve("depth", s["depth"], near_mdot=s["mdot"]).values
        assert again["holdup"] == pytest.approx(3.3, rel=1e-8)
        assert again["mdot"] == pytest.approx(s["mdot"], rel=1e-8)


def test_nonphysical_corrector_is_a_rejected_step():
    """A state with H <= 0 (where the depth would be negative) is refused by the evaluator
    with a ConvergenceError, which the continuation treats as a failed corrector."""
    from granflow_fem.core.errors import ConvergenceError

    c = chute(disc=COARSE)
    c.solve("depth", 1.0)
    sys_, cont = c.system("depth")
    c.model.set_scalar("H", -0.1)
    with pytest.raises(ConvergenceError, match="no physical state"):
        cont.evaluate()


# hard physics (issue 10, item 9): both planes, 5-30 deg, thin to deep, e up to 0.999
HARD = [  # plane, theta, e, target ("depth" or "H", value), expected: "state" or the fate
    ("smooth", 20.0, None, ("depth", 10.0), "state"),
    ("smooth", 20.0, None, ("depth", 0.1), "state"),
    ("smooth", 15.0, 0.999, ("depth", 10.0), "state"),
    ("smooth", 10.0, 0.999, ("depth", 0.1), "state"),
    ("rough", 30.0, None, ("depth", 0.1), "state"),
    ("rough", 15.0, 0.999, ("depth", 1.0), "state"),
    ("rough", 28.0, None, ("depth", 100.0), "state"),
    ("smooth", 25.0, None, ("H", 0.65), "accelerates"),
    ("smooth", 30.0, None, ("H", 1.0), "accelerates"),
    ("smooth", 5.0, None, ("H", 0.65), "arrests"),
    ("rough", 10.0, None, ("H", 2.0), "arrests"),
]


@pytest.mark.parametrize("plane, theta, e, target, expected", HARD)
def test_hard_physics_state_or_reason(plane, theta, e, target, expected):
    """A converged state (the discrete A1-A6 equations satisfied) or the physical reason, and
    then a transient run from rest at that hold-up does what the reason says."""
    over = dict(theta=theta) | ({"e": e} if e else {})
    c = chute(plane, COARSE, **over)
    parameter, value = target
    if expected == "state":
        v = c.solve(parameter, value).values
        assert v["depth" if parameter == "depth" else "holdup"] == pytest.approx(value, rel=1e-9)
        assert steady_residual(c) < 1e-8 and np.isfinite(v["mdot"]) and v["mdot"] > 0
        return
    with pytest.raises(NoSteadyState, match=expected) as err:
        c.solve(parameter, value)
    assert "math domain" not in str(err.value)
    steady, v, peak = released(chute(plane, COARSE, **over), value)
    assert not steady
    if expected == "accelerates":       # still speeding up, far beyond any thin-layer flow
        assert v["mdot"] >= peak and v["mdot"] > 5.0 and v["T_base"] > 1.0
    else:       # no agitation left, at most a creep (of the regularized friction law)
        assert v["mdot"] < 1e-2 and v["T_base"] < 1e-5


@pytest.mark.parametrize("plane, theory, theta, parameter, target", [
    ("smooth", "frictional-collisional", 15.0, "depth", 9.89),
    ("smooth", "collisional", 15.0, "depth", 5.0),
    ("rough", "frictional-collisional", 28.0, "H", 0.3),
    ("rough", "collisional", 20.0, "depth", 2.0),
])
def test_walk_table_gives_the_continuation_state(tmp_path, monkeypatch, plane, theory, theta,
                                                 parameter, target):
    """A solve that reads the walk table of an earlier solve returns the state the march
    returns, with far fewer Newton solves; a deeper target extends the table."""
    import granflow_fem.chute.steady as chute_module
    from granflow_fem.solvers.continuation import Continuation

    monkeypatch.setattr(chute_module, "WALKS", tmp_path)
    params = make_parameters(plane, theory, "cgs", theta=theta)
    corrections = []
    real = Continuation._correct
    monkeypatch.setattr(Continuation, "_correct",
                        lambda self, *a, **k: corrections.append(1) or real(self, *a, **k))
    marched = SteadyStates(params, COARSE).solve(parameter, target)
    cold = len(corrections)
    assert list(tmp_path.glob("*.npz"))
    corrections.clear()
    table = SteadyStates(params, COARSE).solve(parameter, target)
    assert len(corrections) < cold / 2
    # the same points; the Newton solves at the target differ only in round-off (measured
    # 2.5e-15: the LU factorizations before them are not the same ones)
    assert table.values["mdot"] == pytest.approx(marched.values["mdot"], rel=1e-13)
    assert table.values["depth"] == pytest.approx(marched.values["depth"], rel=1e-13)
    deeper = SteadyStates(params, COARSE).solve(parameter, 2.0 * target)
    monkeypatch.setattr(chute_module, "WALKS", tmp_path / "none")
    assert SteadyStates(params, COARSE).solve(parameter, 2.0 * target).values["mdot"] == \
        pytest.approx(deeper.values["mdot"], rel=1e-13)
