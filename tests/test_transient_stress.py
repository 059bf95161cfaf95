"""Stress tests of the time stepping (issue 5, "Stress tests"): energy budgets, far-from-equilibrium
starts, huge and tiny steps, long runs.  60 P2 cells (30 for the start matrix); numbers measured
here are in the docstrings and in docs/verification.md.

Energy budgets.  The pseudo-thermal energy E = int (3/2) nu T* dy~ obeys
dE/dt~ = production - dissipation + wall_flux + work (``ChuteModel.energy_budget``: the energy
residual tested with 1), and the kinetic energy K = int nu u~^2/2 dy~ obeys
dK/dt~ = gravity - shear dissipation - wall work + surface work (the momentum residual tested with
u~; built here from ``ChuteModel.F_steady`` with the test function replaced by (0, u~, 0), split
by integral type: cells = int S u~' - H B u~, plane = S_wall u~(0), surface = -B W u~(1)).
Discretely, with the scheme's rate X_dot (``Integrator.last_rate``), each identity is exactly the
sum of the corresponding Newton residual rows (times u~ for K), so it closes to the Newton
tolerance; in continuous time (E and K from ``observe()``, sources by the trapezoid rule) it
closes to the time-stepping error.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import rel

from granflow_fem.chute.transient import Transient
from granflow_fem.discretize.model import ChuteModel, Discretization
from granflow_fem.core.parameters import make_parameters
from granflow_fem.solvers.timestep import StepPolicy

from dolfinx import fem

TABLE3_H = 5.610658761557587       # Table 3 hold-up (smooth plane, 15 deg, h/d 9.89)
CELLS = 60
MATRIX_CELLS = 30
MAX_STEPS = 3000
WALL_LIMIT_S = 120.0               # per run: a run still going after this is a hang


class Hang(RuntimeError):
    """A run exceeded the wall-clock guard."""



def _field_dofs(model: ChuteModel, i: int) -> np.ndarray:
    (dofs,) = model.V.sub(i).collapse()[1:]
    return np.asarray(dofs).ravel()


class Budgets:
    """Compiled thermal and kinetic budget forms of one model."""

    def __init__(self, model: ChuteModel) -> None:
        self.model = model
        self.thermal = {k: fem.form(f) for k, f in model.energy_budget.items()}
        self.kinetic = {k: fem.form(f) for k, f in model.kinetic_budget.items()}
        self.T_dofs, self.u_dofs = _field_dofs(model, 2), _field_dofs(model, 1)

    def evaluate(self, rate: np.ndarray) -> tuple[dict, dict]:
        """Both budgets at the current state with w_dot = rate (FE part of X_dot)."""
        n = len(self.model.w.x.array)
        self.model.w_dot.x.array[:] = rate[:n]
        th = {k: fem.assemble_scalar(f) for k, f in self.thermal.items()}
        kin = {k: fem.assemble_scalar(f) for k, f in self.kinetic.items()}
        return th, kin

    @staticmethod
    def thermal_source(th: dict) -> float:
        return th["production"] - th["dissipation"] + th["wall_flux"] + th["work"]

    @staticmethod
    def kinetic_source(kin: dict) -> float:
        return kin["gravity"] - kin["dissipation"] - kin["wall"] + kin["surface"]


def _polish(flow: Transient, steps: int = 2) -> float:
    """Full Newton steps on the steady problem F(w, 0) = 0 from the current state (SNES would
    stop at once: its atol 1e-9 is the steady tolerance); returns the last correction (RMS)."""
    integ, sys_ = flow.integrator, flow.integrator.sys
    integ.set_rates(0.0, np.zeros(sys_.m))
    for _ in range(steps):
        F = sys_.residual()
        sys_.jacobian()
        dX = sys_.solve_linear(F)
        sys_.set(sys_.get() - dX)
    return float(np.sqrt(np.mean(dX[:sys_.n] ** 2)))


def _flow(plane: str, theory: str, theta: float, cells: int) -> Transient:
    params = make_parameters(plane, theory, theta=theta)
    return Transient(ChuteModel(params, Discretization(cells=cells)))


def _guarded_run(flow: Transient, scheme: str = "bdf2", on_step=None, **kw):
    """flow.run with finite-state, hold-up and wall-clock checks at every accepted step;
    returns (result, worst mass error)."""
    start, worst = time.perf_counter(), [0.0]
    H = flow.model.scalar("H")

    def check(rec) -> None:
        obs = flow.observe()
        bad = [k for k, v in obs.items() if not math.isfinite(v)]
        assert not bad and np.all(np.isfinite(flow.integrator.sys.get())), (rec.t, bad)
        assert flow.model.scalar("H") == H                 # closed chute: H never moves
        worst[0] = max(worst[0], obs["mass_error"])
        if on_step:
            on_step(rec)
        if time.perf_counter() - start > WALL_LIMIT_S:
            raise Hang(f"still running after {WALL_LIMIT_S} s at t~ = {rec.t:.6g}")

    kw.setdefault("max_steps", MAX_STEPS)
    res = flow.run(scheme, on_step=check, **kw)
    assert worst[0] < 1e-12, worst[0]
    return res, worst[0]


# --- fixtures ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def flow60() -> Transient:
    """Smooth plane 15 deg frictional-collisional, 60 P2 cells."""
    return _flow("smooth", "frictional-collisional", 15.0, CELLS)


@pytest.fixture(scope="module")
def budgets(flow60) -> Budgets:
    return Budgets(flow60.model)


@pytest.fixture(scope="module")
def default_run(coarse, flow60) -> dict:
    """Default BDF2 run from rest at the 60-cell Table 3 hold-up (measured: 86 steps)."""
    flow60.rest(coarse.values["holdup"])
    res, _ = _guarded_run(flow60, "bdf2")
    assert res.steady
    return dict(res=res, obs=flow60.observe(), X=flow60.integrator.sys.get())


def _check_steady_solver_state(flow: Transient, state, tol: float = 1e-6,
                               residual: float = 1e-9) -> None:
    obs = flow.observe()
    assert rel(obs["mdot"], state.values["mdot"]) < tol, (obs["mdot"], state.values["mdot"])
    assert rel(obs["depth"], state.values["depth"]) < tol
    assert flow.steady_residual() < residual
    prof = flow.model.profiles()
    for key in ("nu", "u", "T"):
        ref = state.profiles[key]
        assert np.max(np.abs(prof[key] - ref)) < 1e-5 * np.max(np.abs(ref)), key


# --- 1. energy budgets ---------------------------------------------------------------------------
def test_discrete_budgets_close_at_every_step(flow60, budgets) -> None:
    """From rest at the Table 3 hold-up (BDF2, 86 steps).  With the default Newton tolerance
    (atol = rtol = stol = 1e-9) the thermal identity closes to 3.1e-7 of the largest term (worst
    at t~ 1.8, where the terms are ~2e-3 and Newton stops on its step test) and that gap is the
    sum of the energy rows of the Newton residual to 1.6e-13; with Newton to 1e-12 both budgets
    close to 4e-13 at every step.  Production, both dissipations and the wall work are >= 0."""
    sys_ = flow60.integrator.sys
    snes = sys_.snes
    tolerances = snes.getTolerances()
    rows = []

    def record(rec) -> None:
        rate = flow60.integrator.last_rate
        th, kin = budgets.evaluate(rate)
        R = sys_.residual()                 # rates of the accepted step are still set
        u = flow60.model.w.x.array[budgets.u_dofs]
        rows.append(dict(
            t=rec.t,
            th_gap=th["rate"] - budgets.thermal_source(th),
            th_rows=R[budgets.T_dofs].sum(),
            th_scale=max(abs(v) for v in th.values()),
            kin_gap=kin["rate"] - budgets.kinetic_source(kin),
            kin_rows=R[budgets.u_dofs] @ u,
            kin_scale=max(abs(v) for v in kin.values()),
            signs=min(th["production"], th["dissipation"], kin["dissipation"], kin["wall"])))

    out = {}
    for label, tol in (("default", None), ("tight", 1e-12)):
        rows.clear()
        try:
            if tol:
                snes.setTolerances(rtol=tol, atol=tol, stol=tol)
            flow60.rest(TABLE3_H)
            res, _ = _guarded_run(flow60, "bdf2", on_step=record)
        finally:
            snes.setTolerances(*tolerances)
        assert res.steady, res.reason
        th = max(abs(r["th_gap"]) / r["th_scale"] for r in rows)
        kin = max(abs(r["kin_gap"]) / r["kin_scale"] for r in rows)
        th_id = max(abs(r["th_gap"] - r["th_rows"]) / r["th_scale"] for r in rows)
        kin_id = max(abs(r["kin_gap"] - r["kin_rows"]) / r["kin_scale"] for r in rows)
        out[label] = (th, kin, th_id, kin_id, len(rows))
        # exact identity up to round-off (worst 1.2e-13 absolute at t~ 0.005, terms 3e-3)
        assert th_id < 1e-10 and kin_id < 1e-10, (label, th_id, kin_id)
        assert min(r["signs"] for r in rows) >= -1e-14
        print(f"\n  budgets ({label} Newton, {len(rows)} steps): thermal {th:.1e}, kinetic "
              f"{kin:.1e}; gap - residual rows {th_id:.1e} / {kin_id:.1e}")
    assert out["default"][0] < 1e-6 and out["default"][1] < 1e-6, out["default"]
    assert out["tight"][0] < 1e-9 and out["tight"][1] < 1e-9, out["tight"]


def _continuous_budget_error(flow: Transient, budgets: Budgets, scheme: str,
                             rtol: float) -> tuple[float, float, int]:
    """max_k |Y(t_k) - Y(t_1) - int_{t_1}^{t_k} source dt| / max_k |Y(t_k) - Y(t_1)| for
    Y = E (thermal) and K (kinetic) over a run from rest to t~ = 40, sources by the trapezoid
    rule over the accepted steps."""
    t, E, K, SE, SK = [], [], [], [], []

    def record(rec) -> None:
        th, kin = budgets.evaluate(flow.integrator.last_rate)
        obs = flow.observe()
        t.append(rec.t)
        E.append(obs["thermal"])
        K.append(obs["kinetic"])
        SE.append(budgets.thermal_source(th))
        SK.append(budgets.kinetic_source(kin))

    flow.rest(TABLE3_H)
    res, _ = _guarded_run(flow, scheme, on_step=record, t_final=40.0, until_steady=False,
                          policy=StepPolicy(rtol=rtol, atol=rtol))
    assert res.reason == "t_final"
    t = np.array(t)

    def error(Y, S) -> float:
        Y, S = np.array(Y), np.array(S)
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (S[1:] + S[:-1]) * np.diff(t))])
        return float(np.max(np.abs(Y - Y[0] - integral)) / np.max(np.abs(Y - Y[0])))

    return error(E, SE), error(K, SK), res.steps


@pytest.mark.verify       # three rtols per scheme; test_discrete_budgets_close_at_every_step
@pytest.mark.parametrize("scheme, order", [("bdf2", 2), ("be", 1)])
def test_continuous_budgets_close_to_the_time_stepping_error(flow60, budgets, scheme,
                                                             order) -> None:
    """E(t) and K(t) against the time integral of their sources, rtol = atol = 1e-3, 1e-4, 1e-5
    (t~ 0-40 from rest).  With error-per-step control the global error goes like
    rtol^(p/(p+1)) (dt ~ rtol^(1/(p+1))): 2/3 for BDF2, 1/2 for BE.  Measured (thermal /
    kinetic): BDF2 3.2e-2 / 1.3e-2, 8.4e-3 / 3.6e-3, 1.9e-3 / 9.0e-4 (order 0.61 / 0.58, 36-132
    steps); BE 7.2e-2 / 4.5e-2, 2.4e-2 / 1.6e-2, 7.8e-3 / 5.2e-3 (order 0.48 / 0.47, 56-499)."""
    rtols = (1e-3, 1e-4, 1e-5)
    errs = [_continuous_budget_error(flow60, budgets, scheme, r) for r in rtols]
    expected = order / (order + 1)
    for k, name in ((0, "thermal"), (1, "kinetic")):
        e = [x[k] for x in errs]
        slope = math.log10(e[0] / e[-1]) / math.log10(rtols[0] / rtols[-1])
        print(f"\n  {scheme} {name}: " + ", ".join(f"rtol {r:g}: {x:.2e}" for r, x in
                                                     zip(rtols, e))
              + f"; order in rtol {slope:.2f} (expected {expected:.2f}); steps "
              + "/".join(str(x[2]) for x in errs))
        assert e[0] > e[1] > e[2], e
        assert e[0] / e[-1] > (8.0 if order == 2 else 5.0), e             # a clear factor
        assert abs(slope - expected) < 0.2, slope
        assert e[-1] < (5e-3 if order == 2 else 2e-2), e


# --- 2. far-from-equilibrium starts ---------------------------------------------------------------
CONFIGS = {   # (plane, theory): (theta, H); rough H = 1.2: h/d 2.2-2.3, below the H maximum 1.72
    ("smooth", "frictional-collisional"): (15.0, TABLE3_H),
    ("smooth", "collisional"): (15.0, TABLE3_H),
    ("rough", "frictional-collisional"): (19.5, 1.2),
    ("rough", "collisional"): (19.5, 1.2),
}
DENSE = 0.999          # nu / nu0 of the dense start


def _start(flow: Transient, kind: str, H: float) -> None:
    """rest: T* = 1e-3; hot: T* = 10; dense: nu = 0.999 nu0 with T* from the normal balance
    (collisional), or, where friction alone outweighs the load at that packing (frictional-
    collisional: N_f(0.999 nu0) ~ 1e14), the coldest frictionally packed state (T* = 1e-6,
    nu from N_f = load: nu 0.550-0.579, the densest consistent state)."""
    m = flow.model
    if kind == "rest":
        flow.rest(H)
    elif kind == "hot":
        flow.rest(H, T=10.0)
    elif m.params.p_f > 0:
        flow.rest(H, T=1e-6)
    else:
        nu = DENSE * m.nu0
        W, f1 = m.closures.surface_load(nu, m.nu0, m.params.k_surface), m.closures.f1(nu, m.nu0)
        m.set_scalar("H", H)
        m.set_scalar("nu_s", nu)
        m.set_state(lambda x: 0 * x + nu, lambda x: 0 * x, lambda x: (H * (1 - x) + W) / f1)
        flow.reset()


@pytest.mark.parametrize("plane, theory", list(CONFIGS), ids=[f"{p}-{t}" for p, t in CONFIGS])
def test_far_from_equilibrium_starts_end_steady_or_cleanly(plane, theory) -> None:
    """Rest, hot and dense starts (BDF2, 30 cells).  Each run must reach steady (or stop with a
    runaway / step-size reason: none does) with finite states, H unchanged and int nu dy~ = H to
    1e-12 at every step.  A steady end solves F(w, 0): residual < 1e-9, Newton distance < 1e-8,
    and two full Newton steps on F(w, 0) from there (the polished state) move mdot* by < 1e-8;
    the three starts reach one state (polished mdot* equal to 1e-9).  Measured: every run
    steady; steps (rejected) rest / hot / dense: smooth FC 86 (3) / 261 (141) / 307 (80),
    smooth coll 118 / 122 / 121, rough FC 98 (19) / 130 / 353 (159), rough coll 86 / 134 / 95;
    mass error <= 1.1e-15; 0.1-3.3 s a run; Newton distance 4e-11 - 1e-9, mdot* 1e-11 - 8e-10
    from the polished state.  Steady means the Newton distance alone: with residual < 1e-9 as
    an alternative, rough collisional from rest would stop 2.4e-6 from the steady state, mdot*
    1.6e-6 off."""
    theta, H = CONFIGS[(plane, theory)]
    flow = _flow(plane, theory, theta, MATRIX_CELLS)
    settled = {}
    for kind in ("rest", "hot", "dense"):
        _start(flow, kind, H)
        assert np.all(np.isfinite(flow.integrator.sys.get()))
        res, mass = _guarded_run(flow, "bdf2")
        msg = (f"{plane} {theory} {kind}: {res.reason} after {res.steps} steps at "
               f"t~ {res.t_final:.4g}")
        print(f"\n  {msg} (+{res.rejected_steps} rejected, {res.wall_time_s:.2f} s, "
              f"mass error {mass:.1e})", end="")
        if not res.steady:
            assert res.reason.startswith(("runaway", "step size below")), msg
            continue
        assert flow.steady_residual() < 1e-9, msg
        distance = flow.integrator.steady_distance()
        assert distance < 1e-8, msg
        mdot = flow.observe()["mdot"]
        assert _polish(flow) < 1e-10, msg
        settled[kind] = flow.observe()["mdot"]
        print(f"; Newton distance {distance:.1e}, mdot* {rel(mdot, settled[kind]):.1e} from the "
              f"polished state", end="")
        assert rel(mdot, settled[kind]) < 1e-8, (msg, mdot, settled[kind])
        assert flow.steady_residual() < 1e-9
    assert len(settled) == 3           # measured: all three steady
    ref = settled["rest"]
    assert all(rel(v, ref) < 1e-9 for v in settled.values()), settled


@pytest.mark.parametrize("plane", ["smooth", "rough"])
def test_inconsistent_dense_start_is_made_consistent(plane) -> None:
    """nu = 0.999 nu0 with T* = 1e-3 on the frictional-collisional theory violates the algebraic
    normal balance by ~1e14 (N_f).  No step size can repair an algebraic equation (without
    Transient.balance such a run stops at t = 0 after 12 rejections): reset() solves the
    normal balance for nu at the given T*, H first, and the run reaches the steady state of the
    rest start."""
    theta, H = CONFIGS[(plane, "frictional-collisional")]
    flow = _flow(plane, "frictional-collisional", theta, MATRIX_CELLS)
    m = flow.model
    m.set_scalar("H", H)
    m.set_scalar("nu_s", DENSE * m.nu0)
    m.set_state(lambda x: 0 * x + DENSE * m.nu0, lambda x: 0 * x, lambda x: 0 * x + 1e-3)
    assert flow.normal_balance_error() > 1e8
    flow.reset()
    assert flow.normal_balance_error() < 1e-6
    res, mass = _guarded_run(flow, "bdf2")
    assert res.steady, res.reason
    dense_end = flow.observe()["mdot"]
    flow.rest(H)
    assert _guarded_run(flow, "bdf2")[0].steady
    assert rel(dense_end, flow.observe()["mdot"]) < 1e-6
    assert mass < 1e-12


# --- 3. huge and tiny time steps ------------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["bdf2", "be"])
@pytest.mark.parametrize("policy", [StepPolicy(dt=1e4, dt_max=1e6), StepPolicy(dt=1e-8)],
                         ids=["dt1e4", "dt1e-8"])
def test_huge_and_tiny_first_steps_reach_the_same_state(coarse, flow60, default_run, policy,
                                                        scheme) -> None:
    """From rest at the 60-cell Table 3 hold-up.  dt = 1e4: the first step is refused 11 times
    (Newton) and the run starts at 1e4 * 0.25^11 = 2.4e-3 (BDF2 85 steps + 14 rejected, BE 190 +
    13); dt = 1e-8 grows by 4x a step (BDF2 95 steps, BE 199).  Each ends on the default run's
    state: mdot* within 2.3e-10 relative (1e-6 asserted) and on the steady solver's."""
    flow60.rest(coarse.values["holdup"])
    res, _ = _guarded_run(flow60, scheme, policy=policy)
    assert res.steady, res.reason
    if policy.dt < 1e-6:
        assert res.history[0].dt == policy.dt
    else:                                   # the huge first step is refused and cut
        assert res.history[0].dt < policy.dt
    mdot = flow60.observe()["mdot"]
    print(f"\n  {scheme} dt {policy.dt:g}: {res.steps} steps + {res.rejected_steps} rejected, "
          f"first accepted {res.history[0].dt:.3g}, "
          f"mdot* {rel(mdot, default_run['obs']['mdot']):.1e} from the default run", end="")
    assert rel(mdot, default_run["obs"]["mdot"]) < 1e-6
    _check_steady_solver_state(flow60, coarse)


@pytest.fixture(scope="module")
def nearby(coarse, flow60, default_run) -> np.ndarray:
    """The steady state at 0.98 of the hold-up (bdf2 from rest): a start off the algebraic
    normal balance once H is raised back (the load changes by 2 %)."""
    flow60.rest(0.98 * coarse.values["holdup"])
    res, _ = _guarded_run(flow60, "bdf2")
    assert res.steady
    return flow60.integrator.sys.get()


def _from_nearby(flow: Transient, X: np.ndarray, H: float) -> np.ndarray:
    flow.integrator.sys.set(X)
    flow.model.set_scalar("H", H)
    flow.reset()
    return flow.integrator.sys.get()


@pytest.mark.parametrize("scheme", ["bdf2", "be"])
def test_huge_first_step_from_a_nearby_state_is_taken(coarse, flow60, default_run, nearby,
                                                      scheme) -> None:
    """From the 0.98 H steady state with H raised: the first step dt = 1e4 is accepted as it
    stands (one step is nearly a steady Newton solve) and the run is steady after 6 (BDF2, +7
    rejected: 1e4, 4e4, 1.6e3, 1.5e3, 5.8e3, 1.4e4) or 4 (BE, +3) steps, on the default run's
    state (mdot* 3.8e-10 / 2.4e-10)."""
    _from_nearby(flow60, nearby, coarse.values["holdup"])
    res, _ = _guarded_run(flow60, scheme, policy=StepPolicy(dt=1e4, dt_max=1e6))
    assert res.steady, res.reason
    assert res.history[0].dt == 1e4 and res.steps < 20
    off = rel(flow60.observe()["mdot"], default_run["obs"]["mdot"])
    print(f"\n  {scheme} dt 1e4 from 0.98 H: {res.steps} steps + {res.rejected_steps} rejected, "
          f"steps {[float(f'{r.dt:.3g}') for r in res.history]}, mdot* {off:.1e} from the "
          "default run", end="")
    assert off < 1e-6
    _check_steady_solver_state(flow60, coarse)


@pytest.mark.parametrize("scheme", ["bdf2", "be"])
@pytest.mark.parametrize("dt", [1e-8, 1e-10], ids=["dt1e-8", "dt1e-10"])
def test_tiny_first_step_from_a_nearby_state_reaches_steady(coarse, flow60, default_run, nearby,
                                                            dt, scheme) -> None:
    """The same start with dt = 1e-8 and 1e-10.  At such a step the rows of u~ and T* carry
    1/dt: the residual's round-off floor eps |||J| |X||| (timestep.roundoff_floor) is
    1.30e-16/dt, 1.3e-8 and 1.3e-6, above Newton's atol 1e-9, and the locked plug's stress S
    (index-2-like after the change of H) moves with every rounding of u~ by ~ 1/dt.  With atol
    alone Newton reached the floor (the least residual norm, Newton without tolerances:
    2.8e-17/dt) and then either ended on a line-search step that happened to be tiny (accepted)
    or failed (rejected; every retry, with a smaller step and a higher floor, failed as well):
    with the start perturbed by 4e-16 relative, 25 of 60 dt = 1e-8 runs reached steady and
    none at 1e-9 or 1e-10.  Newton stops at max(atol, floor): the first step is accepted
    after 3 (1e-8) or 4 (1e-10) iterations at a residual 0.28-0.38 of the floor (60 of 60
    perturbed starts each, BDF2 and BE; the Newton correction there is 1.2e-13 / 4e-14 in u~,
    2.7e-7 / 8.0e-6 in S, whose values reach 1.6), and the run reaches the steady solver's
    state (mdot* 3.6e-10 - 6.6e-10 from the default run) in 42-47 steps, none rejected.
    (Before Transient.balance, a jump of nu demanded by the algebraic normal balance stalled
    the line search at t~ = 0.)"""
    _from_nearby(flow60, nearby, coarse.values["holdup"])
    sys_ = flow60.integrator.sys
    first = []

    def record(rec) -> None:
        if not first:
            first.append((sys_.floor, sys_.snes.getFunctionNorm(), rec.newton_its))

    res, _ = _guarded_run(flow60, scheme, on_step=record, policy=StepPolicy(dt=dt))
    assert res.steady, res.reason
    assert res.history[0].dt == dt and res.rejected_steps == 0 and res.steps < 60, \
        (res.history[0].dt, res.rejected_steps, res.steps)
    floor, fnorm, its = first[0]
    off = rel(flow60.observe()["mdot"], default_run["obs"]["mdot"])
    print(f"\n  {scheme} dt {dt:g} from 0.98 H: {res.steps} steps + {res.rejected_steps} rejected; "
          f"first step: floor {floor:.3g}, residual {fnorm:.3g} after {its} Newton iterations; "
          f"mdot* {off:.1e} from the default run", end="")
    assert 0.5e-16 < floor * dt < 3e-16, floor              # measured 1.30e-16 / dt
    assert floor > 10 * sys_.snes.getTolerances()[1]        # the floor decides, not atol
    assert fnorm <= floor and its <= 6, (fnorm, floor, its)
    assert off < 1e-6
    _check_steady_solver_state(flow60, coarse)


def test_a_stalled_line_search_is_not_a_step(flow60) -> None:
    """From the steady state with H cut to 0.9 of it, BDF2 with a first step of 1 extrapolates
    a predictor (dt 16 at t~ 5) where Newton's backtracking line search finds no acceptable
    step; PETSc then reports CONVERGED_SNORM_RELATIVE after 0 iterations with the guess
    unchanged (residual 6e3).  Taken as a step, with a zero error estimate (corrector =
    predictor), it blows the run up (T* overflow at t~ 341); BorderedSystem.solve takes such an
    ending as a failed solve, and the run is steady (31 steps + 8 rejected)."""
    flow60.rest(TABLE3_H)
    assert _guarded_run(flow60, "bdf2")[0].steady
    flow60.model.set_scalar("H", 0.9 * TABLE3_H)
    flow60.reset()
    res, _ = _guarded_run(flow60, "bdf2", policy=StepPolicy(dt=1.0, dt_max=1e6))
    assert res.steady, res.reason
    assert flow60.steady_residual() < 1e-9


# --- 4. long runs ---------------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["be", "bdf2"])
def test_long_run_keeps_the_holdup_and_the_steady_state(coarse, flow60, scheme) -> None:
    """t~ = 1e4 from rest at fixed H without stopping at steady (BE 193 steps, largest 6.4e3;
    BDF2 86, largest 4.6e3): the run lands on t~ = 1e4 exactly, H never changes and
    int nu dy~ = H to 1.1e-15 at every step, and the state stays on the steady solver's: mdot*
    within 1e-7 after t~ = 3000 (measured BDF2 2.4e-8 at the first step past 3000 with the
    degree-6 quadrature, 5.8e-9 with UFL's degree; decaying; BE 1.8e-12) and within
    1e-9 at t~ = 1e4 (BDF2 1.8e-10, BE 9.9e-11); no drift away from it.  The residual at 1e4 is
    only bounded by the last step's Newton tolerance (measured BDF2 7.9e-10): 5e-9 asserted."""
    flow60.rest(coarse.values["holdup"])
    ref = coarse.values["mdot"]
    late = []

    def record(rec) -> None:
        if rec.t > 3000.0:
            late.append(rel(flow60.observe()["mdot"], ref))

    res, mass = _guarded_run(flow60, scheme, on_step=record, t_final=1e4, until_steady=False,
                             max_steps=20000)
    assert res.reason == "t_final" and res.t_final == 1e4, res.reason
    assert len(late) >= 2
    print(f"\n  {scheme} to t~ 1e4: {res.steps} steps, "
          f"largest {max(r.dt for r in res.history):.3g}, mass error {mass:.1e}, "
          "mdot* from the steady solver after 3000: "
          + ", ".join(f"{x:.1e}" for x in late) + f"; residual {flow60.steady_residual():.1e}",
          end="")
    assert max(late) < 1e-7 and late[-1] < 1e-9, late
    _check_steady_solver_state(flow60, coarse, residual=5e-9)
