"""Time stepping of the transient equations (docs/model.md §5a) to the steady states of the steady
solver, by every scheme, and exact restarts from checkpoints.

A layer at rest holding the Table 3 hold-up (smooth plane, 15 deg, frictional-collisional,
H = 5.6107 at h/d 9.89) must flow into the very state that the steady solver finds at h/d 9.89
on the same mesh: mdot* to 1e-6 relative (measured 3e-8 at 200 cells), the same profiles, mass
conserved to 1e-12 (measured 1e-15) and the steady residual below the steady solver's Newton
tolerance 1e-9 (measured 7e-11).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rel

from granflow_fem.chute.transient import Transient
from granflow_fem.discretize.model import ChuteModel, Discretization
from granflow_fem.solvers.timestep import SCHEMES, STEADY_DISTANCE, StepPolicy

COARSE = 60



def _flow(state, fed: bool = False) -> Transient:
    return Transient(ChuteModel(state.params, state.disc), fed=fed)


def _check_reached(flow: Transient, state, res) -> None:
    """flow's current state is the steady state ``state`` of the steady solver."""
    obs = flow.observe()
    assert res.steady and res.reason == "steady", res.reason
    assert rel(obs["mdot"], state.values["mdot"]) < 1e-6, (obs["mdot"], state.values["mdot"])
    assert rel(obs["depth"], state.values["depth"]) < 1e-6
    assert obs["mass_error"] < 1e-12
    assert flow.steady_residual() < 1e-9
    prof = flow.model.profiles()
    for key in ("nu", "u", "T"):
        ref = state.profiles[key]
        assert np.max(np.abs(prof[key] - ref)) < 1e-5 * np.max(np.abs(ref)), key


@pytest.fixture(scope="module")
def coarse_flow(coarse) -> Transient:
    return _flow(coarse)


def test_bdf2_from_rest_reaches_the_table3_state(table3) -> None:
    """Default mesh (200 P2 cells), adaptive BDF2 from rest: the lead's measurement (85 steps,
    mdot* within 3e-8 relative, mass error 1e-15, residual 7e-11)."""
    flow = _flow(table3)
    flow.rest(table3.values["holdup"])
    before = flow.observe()
    assert before["mdot"] == 0.0 and before["mass_error"] < 1e-12   # really at rest
    res = flow.run("bdf2")
    _check_reached(flow, table3, res)
    assert res.steps < 300                               # measured 85 (+3 rejected)
    assert res.history[-1].rate < 1e-9


@pytest.mark.parametrize("scheme", ["be", "bdf2", "ts-bdf", "ts-pseudo"])
def test_every_scheme_from_rest_reaches_the_steady_state(coarse, coarse_flow, scheme) -> None:
    """60 cells: be 191 steps, bdf2 84, ts-bdf 122, ts-pseudo 114 (0.3-1.5 s each)."""
    coarse_flow.rest(coarse.values["holdup"])
    res = coarse_flow.run(scheme)
    _check_reached(coarse_flow, coarse, res)


def test_arkimex_from_a_nearby_state(coarse, coarse_flow) -> None:
    """Fully implicit ARKIMEX (slow from rest: 56 steps + 30 rejected, 2 s): from the steady
    state at 1 % less hold-up (found by ts-pseudo), with the hold-up raised back."""
    H = coarse.values["holdup"]
    coarse_flow.rest(0.99 * H)
    assert coarse_flow.run("ts-pseudo").steady
    assert rel(coarse_flow.observe()["mdot"], coarse.values["mdot"]) > 1e-3    # elsewhere
    coarse_flow.model.set_scalar("H", H)
    coarse_flow.reset()
    res = coarse_flow.run("ts-arkimex", policy=StepPolicy(dt=0.1))
    _check_reached(coarse_flow, coarse, res)


def test_the_first_step_of_a_new_run_is_the_policy_dt(coarse, coarse_flow) -> None:
    """reset()/rest() start a new run: a previous run's last step (~1e3 when steady) must not
    become the first step from rest (it made the step counts depend on what ran before)."""
    coarse_flow.rest(coarse.values["holdup"])
    coarse_flow.run("bdf2")
    coarse_flow.rest(coarse.values["holdup"])
    res = coarse_flow.run("be", t_final=0.01, until_steady=False,
                          policy=StepPolicy(dt=1e-3, grow=1.0))
    assert res.history[0].dt == pytest.approx(1e-3, rel=1e-12)
    assert res.t_final == pytest.approx(0.01, rel=1e-12)


def test_unknown_scheme_is_refused(coarse_flow) -> None:
    with pytest.raises(ValueError, match="scheme"):
        coarse_flow.run("rk4")
    assert set(SCHEMES) == {"be", "bdf2", "ts-bdf", "ts-arkimex", "ts-pseudo"}


@pytest.mark.parametrize("scheme", SCHEMES)
def test_a_run_until_steady_ends_at_the_first_steady_step(coarse, coarse_flow, scheme) -> None:
    """Every scheme stops at the first accepted step where the steady criterion holds (RMS rate
    below steady_tol, estimated distance below STEADY_DISTANCE, judged here after each step),
    not later (PETSc TS carried on to t~ = 1e12 when told between its steps), and that state is
    the steady solution of the same residual (Newton on F(w, 0) = 0 from it) to the RMS
    distance STEADY_DISTANCE (measured 3.5e-10 to 9.5e-10)."""
    integ = coarse_flow.integrator
    coarse_flow.rest(coarse.values["holdup"])
    held: list[bool] = []
    res = coarse_flow.run(scheme, on_step=lambda rec: held.append(integ.is_steady(rec.rate, 1e-9)),
                          policy=StepPolicy(dt=0.1) if scheme == "ts-arkimex" else None)
    assert held.index(True) == len(held) - 1 == res.steps - 1
    assert res.t_final == res.history[-1].t == integ.t
    _check_reached(coarse_flow, coarse, res)
    n = integ.sys.n
    X = integ.sys.get()[:n]
    coarse_flow.settle()
    assert np.sqrt(np.mean((X - integ.sys.get()[:n]) ** 2)) < STEADY_DISTANCE


# --- checkpoints -----------------------------------------------------------------------------
@pytest.mark.parametrize("scheme, fed", [("bdf2", False), ("bdf2", True), ("be", False)],
                         ids=["bdf2-closed", "bdf2-fed", "be-closed"])
def test_checkpoint_restart_is_bit_for_bit(coarse, tmp_path, scheme, fed) -> None:
    """Run to t~ = 20 and checkpoint; continuing in the same process to 40 and continuing a new
    model from the file to 40 give identical states (history, next step, H and feed restored).
    The fed chute (feed 3, L~ = 10) has H among the unknowns."""
    H = coarse.values["holdup"]

    def start() -> Transient:
        flow = _flow(coarse, fed=fed)
        flow.rest(H)
        if fed:
            flow.set_feed(3.0, relax=10.0)
        return flow

    a = start()
    first = a.run(scheme, t_final=20.0, until_steady=False)
    assert first.reason == "t_final" and a.integrator.t == 20.0
    path = tmp_path / "run.npz"
    a.save(path)
    second = a.run(scheme, t_final=40.0, until_steady=False)

    b = _flow(coarse, fed=fed)
    b.load(path)
    assert b.integrator.t == 20.0
    if fed:
        b.set_feed(-1.0, relax=1.0)          # must come from the file
        b.load(path)
        assert b.feed_rate == 3.0 and b.relax == 10.0
    resumed = b.run(scheme, t_final=40.0, until_steady=False)
    assert resumed.steps == second.steps and resumed.rejected_steps == second.rejected_steps
    Xa, Xb = a.integrator.sys.get(), b.integrator.sys.get()
    assert np.array_equal(Xa, Xb)
    assert a.observe()["mdot"] == b.observe()["mdot"]
    assert [r.dt for r in resumed.history] == [r.dt for r in second.history]
    if fed:
        assert a.model.scalar("H") != H        # the hold-up moved and was restored exactly


def test_checkpoint_of_another_discretization_or_chute_is_refused(coarse, tmp_path) -> None:
    flow = _flow(coarse)
    flow.rest(coarse.values["holdup"])
    flow.run("bdf2", t_final=1.0, until_steady=False)
    path = tmp_path / "c.npz"
    flow.save(path)
    with pytest.raises(ValueError, match="P2"):
        Transient(ChuteModel(coarse.params, Discretization(cells=COARSE + 2))).load(path)
    with pytest.raises(ValueError, match="closed"):
        _flow(coarse, fed=True).load(path)


def test_fed_chute_settles_at_the_feed_rate(coarse) -> None:
    """Fed from rest at the Table 3 hold-up with mdot_feed = the Table 3 mdot*: the hold-up is
    an unknown (balance 5c), and the run ends on the Table 3 state of the steady solver (85
    steps): mdot* = feed, and the hold-up and depth of that state."""
    flow = _flow(coarse, fed=True)
    flow.rest(coarse.values["holdup"])
    flow.set_feed(coarse.values["mdot"], relax=10.0)
    res = flow.run("bdf2")
    _check_reached(flow, coarse, res)
    assert rel(flow.model.scalar("H"), coarse.values["holdup"]) < 1e-6


def test_a_refused_run_leaves_the_flow_as_it_was(coarse) -> None:
    """A run without a layer, or with an unknown scheme, is refused before the state or the
    solvers change: the same flow then takes its first step at the policy's dt (a refused
    run that had reset a chute without a hold-up left NaN states to every later run)."""
    flow = _flow(coarse)
    with pytest.raises(ValueError, match="hold-up"):
        flow.run("bdf2")
    flow.rest(coarse.values["holdup"])
    with pytest.raises(ValueError, match="scheme"):
        flow.run("rk4")
    res = flow.run("be", t_final=0.01, until_steady=False, policy=StepPolicy(dt=1e-3, grow=1.0))
    assert res.history[0].dt == pytest.approx(1e-3, rel=1e-12)
    assert res.t_final == pytest.approx(0.01, rel=1e-12) and res.steps == 10
