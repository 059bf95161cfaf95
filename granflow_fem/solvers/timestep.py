"""Implicit time integration of a residual F(w, w_dot) = 0 on DOLFINx forms (physics-free).

The residual is written once with its rates as Functions (``w_dot`` for the finite-element state,
one R-space rate per scalar with an ODE).  Every implicit scheme here sees the same forms through
one substitution,

    w_dot -> a w + b,        s_dot -> a s + b_s,

with ``a`` a Constant and ``b`` a history Function.  Backward Euler is a = 1/dt, b = -w_n/dt;
variable-step BDF2 (step ratio r = dt_n/dt_{n-1}) is

    a = (1 + 2r) / ((1 + r) dt),   b = [-(1 + r) w_n + r^2/(1 + r) w_{n-1}] / dt;

PETSc TS, which asks for F(t, x, x_dot) and dF/dx + shift dF/dx_dot, gets a = 0, b = x_dot and
a = shift, b = x_dot - shift x.  The Jacobian of the substituted form is therefore exactly
dF/dw + a dF/dw_dot, and with a = 0, b = 0 the forms are the steady problem.

Step-size control (``be``, ``bdf2``): the local error is estimated from the difference between the
corrector and an explicit extrapolation of the last states (Milne's device), measured in the
weighted RMS norm |e / (atol + rtol |X|)|; a step with error above 1 or a failed Newton solve is
rejected and retried with a smaller step.  The run is steady when the RMS rate |X_dot| of the
finite-element unknowns falls below ``steady_tol`` *and* the state solves the steady problem
F(w, 0) = 0: its Newton correction -J^-1 F (an estimate of the distance to the steady state) has
an RMS below ``STEADY_DISTANCE``.  A slowly creeping state can have a tiny rate far from steady,
and a small residual does not mean a small distance along slow (nearly singular) directions;
the residual itself has a round-off floor that grows as the Coulomb regularization eps shrinks.

Round-off floor of a step.  The rows that carry a ~ 1/dt have entries a dF/dw_dot: rounding X to
doubles alone changes the residual by up to ``roundoff_floor`` = eps_mach |||J| |X|||_2 (J the
step's Jacobian, a dF/dw_dot included), and no Newton iterate can be held below that.  Measured
(Table 3 point, 60 P2 cells, first BE step, Newton without tolerances): the least residual norm
reached is 0.16-0.27 of it at every dt from 1e-4 to 1e-10, from rest and from a steady state
whose H was changed by 2 % (floor 1.30e-16/dt there, least residual 2.8e-17/dt: 2.8e-9 at
dt = 1e-8, above Newton's atol 1e-9 below dt = 3e-8).  Below that step a Newton iterate at the
floor wanders in the noise: its line search fails (a failed step; every retry, smaller, has a
higher floor) or ends on a tiny step that passes the step-length test, and which one depended on
the last bits of the start (25 of 60 first steps of 1e-8 accepted, none of 1e-9).  A step's
Newton solve therefore stops at a residual norm of max(atol, roundoff_floor at its guess)
(``_StepSystem``): those first steps are accepted after 3-5 iterations at 0.26-0.38 of the
floor, their differential unknowns within 5e-13 of the next Newton iterate; an algebraic
unknown of index-2 type (a locked plug's stress under the inverse friction law, set by the
plug's acceleration a (u~ - u~_n), which moves by a times every rounding of u~) is then only
determined to 3e-7 (dt = 1e-8) and 8e-6 (1e-9, 1e-10) against values of 1.6; it carries no
history and is solved again at every step.  Where the floor is below atol (dt > 1.3e-7 from
that state, dt > 3e-9 from rest) nothing changes.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import ufl
from petsc4py import PETSc

from dolfinx import fem

from ..core.errors import ConvergenceError
from ..core.signals import deferred_interrupt, interrupt_pending
from .bordered import BorderedSystem

SCHEMES = ("be", "bdf2", "ts-bdf", "ts-arkimex", "ts-pseudo")
STEADY_DISTANCE = 1e-9      # RMS distance to the steady state (transformed unknowns) for "steady"
EPS = float(np.finfo(float).eps)


def roundoff_floor(indptr: np.ndarray, indices: np.ndarray, values: np.ndarray,
                   X: np.ndarray) -> float:
    """eps_mach |||A| |X|||_2 for A in CSR form (every row non-empty): the change of a residual
    with Jacobian A that rounding X to doubles can cause, the least residual norm a Newton
    iterate can be held to."""
    return EPS * float(np.linalg.norm(np.add.reduceat(np.abs(values * X.take(indices)),
                                                      indptr[:-1])))


class _StepSystem(BorderedSystem):
    """The bordered system of a time step: once ``step_atol`` is set (by Integrator.step, before
    its Newton solve), the next Jacobian -- the solve's first, at the step's guess -- sets the
    SNES absolute tolerance to max(step_atol, the round-off floor of the residual there) and
    clears ``step_atol``; ``floor`` keeps that floor.  (Once a step: the floor at the guess and
    at the solution agree within 2 % in the measurements of the module docstring; the product
    costs 0.07 ms on 200 cells, a tenth of the Jacobian's assembly.)"""

    step_atol: float | None = None
    floor: float = 0.0

    def jacobian(self, X: np.ndarray | None = None) -> PETSc.Mat:
        A = super().jacobian(X)
        if self.step_atol is not None:
            # the CSR arrays BorderedSystem.jacobian has just put into A (fixed pattern, no
            # empty row)
            if not hasattr(self, "_columns"):
                self._columns = self._indices.astype(np.intp)
            self.floor = roundoff_floor(self._indptr, self._columns, self._data, self.get())
            self.snes.setTolerances(atol=max(self.step_atol, self.floor))
            self.step_atol = None
        return A


@dataclass
class StepPolicy:
    """Adaptive time-step policy.

    Attributes:
        dt: first step; dt_min, dt_max: bounds; rtol, atol: local error tolerances;
        safety, grow, shrink: step-update factors; max_newton: a step whose Newton solve needs
        more iterations than this is repeated with a smaller step.
    """

    dt: float = 1e-3
    dt_min: float = 1e-10
    dt_max: float = 1e6
    rtol: float = 1e-4
    atol: float = 1e-4
    safety: float = 0.9
    grow: float = 4.0
    shrink: float = 0.25
    max_newton: int = 16


@dataclass
class Record:
    """One accepted step: its time, step size, Newton iterations and the rate norm."""

    t: float
    dt: float
    newton_its: int
    rate: float


@dataclass
class RunResult:
    """What a run did: final time, accepted and rejected steps, why it stopped."""

    t_final: float
    steps: int
    rejected_steps: int
    steady: bool
    reason: str
    wall_time_s: float
    history: list[Record] = field(default_factory=list)


class Integrator:
    """Implicit integration of [F(w, w_dot); G(w, s, s_dot)] = 0 in X = [w dofs, s].

    Args:
        F: residual form in the test function of w's space, containing ``w_dot``.
        w, w_dot: the state and its rate (Functions on the same space).
        scalars: R-space unknowns s_j, closed by ``constraints`` (one scalar form each).
        rates: scalar -> its rate Function, for the scalars that obey an ODE (the others are
            algebraic).
        at_time: called with the new time before each solve (to set Constants or scalars of
            forms that depend on t explicitly: sources, a ramped feed rate).
        options: PETSc options of the Newton solver of each step.
        pivoting: the system has zero diagonal entries (see BorderedSystem).
    """

    def __init__(self, F: ufl.Form, w: fem.Function, w_dot: fem.Function,
                 scalars: Sequence[fem.Function] = (), constraints: Sequence[ufl.Form] = (),
                 rates: dict[fem.Function, fem.Function] | None = None,
                 at_time: Callable[[float], None] | None = None, options: dict | None = None,
                 prefix: str = "granflow_step_", pivoting: bool = False) -> None:
        rates = rates or {}
        self.w, self.scalars, self.at_time = w, list(scalars), at_time
        self.a = fem.Constant(w.function_space.mesh, 0.0)
        self.b_w = fem.Function(w.function_space)
        self.b_s = {s: fem.Function(s.function_space) for s in rates}
        sub = {w_dot: self.a * w + self.b_w}
        sub.update({rates[s]: self.a * s + self.b_s[s] for s in rates})
        Ft = ufl.replace(F, sub)
        Gt = [ufl.replace(g, sub) for g in constraints]
        self.sys = _StepSystem(Ft, w, scalars, Gt, options=options, prefix=prefix,
                               pivoting=pivoting)
        n = self.sys.n
        # which entries of X have a rate: the FE dofs (until initialize() finds those without
        # one, see _find_algebraic_dofs) and the ODE scalars
        self.dynamic = np.zeros(self.sys.m, dtype=bool)
        self.dynamic[:n] = True
        for j, s in enumerate(self.scalars):
            self.dynamic[n + j] = s in rates
        self._algebraic_found = False
        self.t = 0.0
        self.history: list[tuple[float, np.ndarray]] = []   # (t, X), newest last, at most 3
        self.dt_next: float | None = None    # the step the controller chose last
        self.last_rate: np.ndarray | None = None

    # --- the substitution ---------------------------------------------------------------
    def set_rates(self, a: float, B: np.ndarray) -> None:
        """Set w_dot = a w + B[:n] and s_dot = a s + B[n+j] for the ODE scalars."""
        n = self.sys.n
        self.a.value = a
        if self._algebraic_found and not self.dynamic[:n].all():
            # equilibrate the Newton systems: the differential unknowns' rows and columns carry
            # a ~ 1/dt, the algebraic ones' (index-2-like: a locked plug's stress) ~ dt
            d = np.ones(self.sys.m)
            if a > 0:
                d[:n] = np.where(self.dynamic[:n], a**-0.5, a**0.5)
            self.sys.set_scaling(d)
        self.b_w.x.array[:n] = B[:n]
        for j, s in enumerate(self.scalars):
            if s in self.b_s:
                self.b_s[s].x.array[:] = B[n + j]

    def is_steady(self, rate: float, tol: float) -> bool:
        """The steady criterion: RMS rate below tol and distance to the steady state below
        STEADY_DISTANCE."""
        return rate < tol and self.steady_distance() < STEADY_DISTANCE

    def steady_residual_vector(self) -> np.ndarray:
        """The residual of the steady problem F(w, 0) = 0 at the current state."""
        self.set_rates(0.0, np.zeros(self.sys.m))
        return self.sys.residual()

    def steady_distance(self) -> float:
        """RMS over the finite-element unknowns of one Newton correction of F(w, 0) = 0."""
        F = self.steady_residual_vector()
        self.sys.jacobian()
        return float(np.sqrt(np.mean(self.sys.solve_linear(F)[: self.sys.n] ** 2)))

    def steady_residual(self) -> float:
        """Max-norm of the steady residual F(w, 0) = 0 at the current state."""
        return float(np.max(np.abs(self.steady_residual_vector())))

    def linearization(self) -> tuple[PETSc.Mat, PETSc.Mat]:
        """(J, M) = (dR/dX, dR/dX_dot) at the current state with X_dot = 0: the pencil of the
        linear stability problem J x + sigma M x = 0 (R linear in the rates, so
        M = [dR/dX at a = 1, b = -X] - [dR/dX at a = 0])."""
        X = self.sys.get()
        B = np.where(self.dynamic, -X, 0.0)
        self.set_rates(1.0, B)
        M = self.sys.jacobian(X).copy()
        self.set_rates(0.0, np.zeros(self.sys.m))
        J = self.sys.jacobian(X).copy()
        M.axpy(-1.0, J, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)  # both sys.A
        return J, M

    # --- state ---------------------------------------------------------------------------
    def initialize(self, t: float = 0.0) -> None:
        """Start from the current state of w and the scalars at time t (a new run: the first
        step is the policy's dt, not the last run's)."""
        self.t = t
        self.history = [(t, self.sys.get())]
        self.dt_next = None
        self._find_algebraic_dofs()

    def _find_algebraic_dofs(self) -> None:
        """Mark the FE dofs whose rate appears nowhere in F (zero columns of dF/dw_dot, e.g. a
        stress field given by an algebraic law) as algebraic: they take no predictor and no part
        in the local error estimate, which for such (possibly index-2-like) unknowns measures
        nothing about the accuracy of the differential ones and cuts the steps to nothing."""
        if self._algebraic_found:
            return
        J, M = self.linearization()
        _, cols, vals = M.getValuesCSR()
        J.destroy()
        M.destroy()
        weight = np.bincount(cols, weights=np.abs(vals), minlength=self.sys.m)
        n = self.sys.n
        self.dynamic[:n] = weight[:n] > 0.0
        self._algebraic_found = True

    def restore(self, times: Sequence[float], states: Sequence[np.ndarray],
                dt_next: float | None = None) -> None:
        """Restart exactly from saved history (oldest first) and next step, as written by
        ``checkpoint``."""
        self.history = [(float(t), np.array(X)) for t, X in zip(times, states)]
        self.dt_next = float(dt_next) if dt_next else None
        self.t = self.history[-1][0]
        self.sys.set(self.history[-1][1])
        self._find_algebraic_dofs()

    def checkpoint(self) -> dict:
        """What is needed to continue the run exactly: times and states (oldest first) and the
        next step size."""
        return {"times": np.array([t for t, _ in self.history]),
                "states": np.array([X for _, X in self.history]),
                "dt_next": self.dt_next or 0.0}

    def rate(self) -> float:
        """RMS norm of dX/dt of the finite-element unknowns over the last step."""
        if len(self.history) < 2:
            return math.inf
        (t0, X0), (t1, X1) = self.history[-2:]
        n = self.sys.n
        return float(np.sqrt(np.mean(((X1[:n] - X0[:n]) / (t1 - t0)) ** 2)))

    # --- one step ------------------------------------------------------------------------
    def _coefficients(self, dt: float, order: int) -> tuple[float, np.ndarray]:
        (tn, Xn) = self.history[-1]
        if order == 1:
            return 1.0 / dt, -Xn / dt
        (tp, Xp) = self.history[-2]
        r = dt / (tn - tp)
        return (1 + 2 * r) / ((1 + r) * dt), (-(1 + r) * Xn + r * r / (1 + r) * Xp) / dt

    def _predict(self, dt: float, order: int) -> np.ndarray:
        """Explicit extrapolation of the last order + 1 states to t + dt."""
        pts = self.history[-(order + 1):]
        t_new = self.history[-1][0] + dt
        X = np.zeros_like(pts[-1][1])
        for i, (ti, Xi) in enumerate(pts):       # Lagrange interpolation through the points
            li = 1.0
            for j, (tj, _) in enumerate(pts):
                if j != i:
                    li *= (t_new - tj) / (ti - tj)
            X += li * Xi
        return X

    def step(self, dt: float, order: int, policy: StepPolicy) -> tuple[int, float]:
        """Try one step; returns (Newton iterations, error norm).  The state advances only on
        success (error norm <= 1); a failed or too hard Newton solve gives an infinite error."""
        order = min(order, len(self.history))
        a, B = self._coefficients(dt, order)
        self.set_rates(a, B)
        if self.at_time is not None:
            self.at_time(self.t + dt)
        Xn = self.history[-1][1]
        pred = self._predict(dt, order) if len(self.history) > order else None
        guess = Xn.copy() if pred is None else np.where(self.dynamic, pred, Xn)
        atol = self.sys.snes.getTolerances()[1]
        self.sys.step_atol = atol           # Newton to max(atol, round-off floor): _StepSystem
        try:
            its = self.sys.solve(guess)
        except ConvergenceError:
            its = policy.max_newton + 1
        except KeyboardInterrupt:            # interrupted: the step is not taken
            self.sys.set(Xn)
            raise
        finally:
            self.sys.step_atol = None
            self.sys.snes.setTolerances(atol=atol)
        if its > policy.max_newton:
            self.sys.set(Xn)
            return its, math.inf
        X = self.sys.get()
        if pred is not None:
            h = [t for t, _ in self.history[-(order + 1):]] + [self.t + dt]
            if order == 1:       # BE: LTE = dt^2/2 X'' ; X - pred = X''/2 dt (dt + dt_prev)
                c = dt / (h[-1] - h[-3])
            else:                # BDF2: C = 2/9 against the quadratic extrapolation's 1
                c = 2.0 / 11.0
            e = c * (X - pred)
            scale = policy.atol + policy.rtol * np.maximum(np.abs(X), np.abs(Xn))
            err = float(np.sqrt(np.mean((e[self.dynamic] / scale[self.dynamic]) ** 2)))
        else:
            err = 0.0
        if not err <= 1.0:
            self.sys.set(Xn)
            return its, err
        self.t += dt
        self.history = (self.history + [(self.t, X)])[-3:]
        self.last_rate = a * X + B          # X_dot of the accepted step, as the scheme saw it
        return its, err

    # --- runs ---------------------------------------------------------------------------
    def run(self, scheme: str = "bdf2", t_final: float = math.inf, until_steady: bool = True,
            steady_tol: float = 1e-9, policy: StepPolicy | None = None, max_steps: int = 100000,
            on_step: Callable[[Record], None] | None = None,
            stop: Callable[[], str | None] | None = None) -> RunResult:
        """Integrate until t_final, or until steady (RMS rate < steady_tol) if asked.

        ``on_step`` is called after every accepted step (output, progress, checkpoints);
        ``stop`` may return a reason to end the run early (e.g. a runaway state).
        """
        if scheme not in SCHEMES:
            raise ValueError(f"scheme {scheme!r} is not one of {SCHEMES}")
        if not self.history:
            self.initialize(self.t)
        if scheme.startswith("ts-"):
            return self._run_ts(scheme[3:], t_final, until_steady, steady_tol,
                                policy or StepPolicy(), max_steps, on_step, stop)
        p = policy or StepPolicy()
        order_max = 1 if scheme == "be" else 2
        dt, steps, rejected = self.dt_next or p.dt, 0, 0
        records: list[Record] = []
        start = _time.perf_counter()
        reason, steady = "max_steps", False
        while steps < max_steps:
            if self.t >= t_final * (1 - 1e-14):
                reason = "t_final"
                break
            dt = min(dt, p.dt_max)
            h = min(dt, t_final - self.t)
            order = min(order_max, len(self.history))
            its, err = self.step(h, order, p)
            if not err <= 1.0:
                rejected += 1
                dt = h * (p.shrink if not math.isfinite(err) else
                          max(p.shrink, p.safety * err ** (-1.0 / (order + 1))))
                if dt < p.dt_min:
                    reason = f"step size below {p.dt_min:g} at t = {self.t:.6g}"
                    break
                continue
            steps += 1
            factor = p.grow if err == 0.0 else min(p.grow, p.safety * err ** (-1.0 / (order + 1)))
            if h == dt:          # a step cut short to land on t_final does not set the size
                dt *= max(factor, p.shrink)
            self.dt_next = dt    # before on_step: a checkpoint there continues exactly
            rec = Record(self.t, h, its, self.rate())
            records.append(rec)
            if on_step:
                on_step(rec)
            if until_steady and self.is_steady(rec.rate, steady_tol):
                reason, steady = "steady", True
                break
            if stop and (why := stop()):
                reason = why
                break
        return RunResult(self.t, steps, rejected, steady, reason,
                         _time.perf_counter() - start, records)

    def _run_ts(self, kind: str, t_final: float, until_steady: bool, steady_tol: float,
                p: StepPolicy, max_steps: int, on_step, stop) -> RunResult:
        """The same forms integrated by PETSc TS (bdf, arkimex fully implicit, pseudo)."""
        sys_ = self.sys
        ts = PETSc.TS().create(PETSc.COMM_SELF)
        ts.setType({"bdf": PETSc.TS.Type.BDF, "arkimex": PETSc.TS.Type.ARKIMEX,
                    "pseudo": PETSc.TS.Type.PSEUDO}[kind])
        if kind == "arkimex":
            ts.setARKIMEXFullyImplicit(True)
        x = sys_.A.createVecRight()
        r = sys_.A.createVecLeft()
        mask = self.dynamic

        def ifunction(ts_, t, X, Xdot, R):
            B = Xdot.array_r.copy()
            B[~mask] = 0.0
            self.set_rates(0.0, B)
            if self.at_time is not None:
                self.at_time(t)
            R.array[:] = np.nan_to_num(sys_.residual(X.array_r.copy()), nan=1e100,
                                       posinf=1e100, neginf=-1e100)

        def ijacobian(ts_, t, X, Xdot, shift, A, P):
            Xa = np.nan_to_num(X.array_r, nan=0.0, posinf=0.0, neginf=0.0)
            B = Xdot.array_r.copy() - shift * Xa
            B[~mask] = 0.0
            self.set_rates(shift, B)
            if self.at_time is not None:
                self.at_time(t)
            sys_.jacobian(Xa)
            return True

        ts.setIFunction(ifunction, r)
        ts.setIJacobian(ijacobian, sys_.A)
        ts.setTime(self.t)
        ts.setTimeStep(p.dt)
        ts.setMaxTime(t_final if math.isfinite(t_final) else 1e12)
        ts.setMaxSteps(max_steps)
        ts.setExactFinalTime(PETSc.TS.ExactFinalTime.MATCHSTEP)
        # the algebraic unknowns take no part in the error control (see _find_algebraic_dofs):
        # an infinite tolerance removes a component from PETSc's local error norm
        rtol, atol = x.duplicate(), x.duplicate()
        rtol.array[:] = np.where(mask, p.rtol, math.inf)
        atol.array[:] = np.where(mask, p.atol, math.inf)
        ts.setTolerances(rtol=rtol, atol=atol)
        ts.setMaxSNESFailures(200)           # finite: a diverging run must end, not loop
        ts.setMaxStepRejections(30)
        snes = ts.getSNES()
        snes.getKSP().setType("preonly")
        snes.getKSP().getPC().setType("lu")
        snes.getKSP().getPC().setFactorSolverType(sys_.lu)
        snes.setTolerances(rtol=1e-10, atol=1e-12, max_it=p.max_newton)
        ts.setFromOptions()
        records: list[Record] = []
        state = {"reason": None, "step": 0}
        start = _time.perf_counter()

        def post_step(ts_) -> None:
            # a post-step, not a monitor: TSStep resets a reason set between steps (a monitor
            # runs before the next TSStep), TSSolve's loop ends on one set here, after the
            # accepted step it was decided on
            k, t = ts_.getStepNumber(), ts_.getTime()
            if k == state["step"]:           # no step accepted since the last call
                return
            state["step"] = k
            Xa = ts_.getSolution().array_r.copy()
            t_prev = self.history[-1][0]
            self.t = t
            self.history = (self.history + [(t, Xa)])[-3:]
            sys_.set(Xa)
            rate = self.rate()
            rec = Record(t, t - t_prev, snes.getIterationNumber(), rate)
            records.append(rec)
            if on_step:
                on_step(rec)
            why = "steady" if until_steady and self.is_steady(rate, steady_tol) else \
                (stop() if stop else None)
            if why:
                state["reason"] = why
            if why or interrupt_pending():   # an interrupt: ts.solve's section raises it
                ts_.setConvergedReason(PETSc.TS.ConvergedReason.CONVERGED_USER)

        ts.setPostStep(post_step)
        x.array[:] = self.history[-1][1]
        with deferred_interrupt():       # not inside PETSc's frames: core.signals
            ts.solve(x)
        names = {v: k for k, v in PETSc.TS.ConvergedReason.__dict__.items() if k.isupper()}
        reason = state["reason"] or names.get(ts.getConvergedReason(), str(ts.getConvergedReason()))
        return RunResult(self.t, len(records), ts.getStepRejections(), reason == "steady",
                         reason, _time.perf_counter() - start, records)
