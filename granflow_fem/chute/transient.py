"""Time-dependent chute flow and the linear stability of its steady states.

A closed chute keeps its hold-up H (docs/model.md §5a: H fixed, the surface volume fraction nu_s is
the algebraic unknown of the surface condition).  A fed chute (docs/model.md §5c) has H an unknown
with the lumped balance

    dH/dt~ = (mdot_feed - mdot*) / L~,

where L~ (``relax``) is a relaxation length in particle diameters.  Both integrate the one
residual ``ChuteModel.F`` with :class:`granflow_fem.timestep.Integrator`, and the stability of a
steady state is the rightmost eigenvalue of the same residual's pencil (J, M).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dolfinx import fem

from ..core.errors import ConvergenceError
from ..core.files import atomic_savez
from ..core.parameters import StateValues, metadata_changes
from ..core.signals import deferred_interrupt
from ..discretize.model import ChuteModel
from ..solvers.stability import resolution, rightmost
from ..solvers.timestep import SCHEMES, Integrator, Record, RunResult, StepPolicy
from .metadata import run_metadata

T_REST = 1e-3        # T* of the "rest" initial state (a still, barely agitated layer)
RUNAWAY_DEPTH = 1e4  # h/d beyond which a run is reported as running away
BALANCE_TOL = 1e-6   # a start whose normal balance is off by more is made consistent
RELEASE_TIME = 1e4   # t~ a layer released from rest is followed (Transient.release),
RELEASE_STEPS = 1000  # in at most this many steps,
RELEASE_DT_MIN = 1e-6 # none shorter than this (else it cannot be followed)
ARREST_MDOT = 1e-3   # mdot* below which a layer with T* at the plane below T_REST is at rest
RUNAWAY_GROWTH = 2.0  # a runaway dilates the layer at least this many times its start depth


@dataclass
class FlowResult(RunResult, StateValues):
    """A run of a chute: what the time stepper did and the state it ended in (``values``:
    :meth:`ChuteModel.evaluate`, with mdot*, the hold-up and the depth as attributes too; the
    energies of :meth:`Transient.observe` need forms of their own, compiled only where asked)."""

    values: dict = field(default_factory=dict)


class Transient:
    """Transient flow of one ChuteModel, closed (fixed H) or fed (H obeys 5c).

    Args:
        model: the chute model (its state w, scalars and residual F are used in place).
        fed: flow-rate control of docs/model.md §5c instead of a fixed hold-up.
        feed: mdot_feed as a function of t~ (fed chute; default: constant, set by ``set_feed``).
        relax: the relaxation length L~ of the fed chute (this flow's own; see ``set_feed``).
    """

    def __init__(self, model: ChuteModel, fed: bool = False,
                 feed: Callable[[float], float] | None = None, relax: float = 10.0) -> None:
        self.model, self.fed, self.feed = model, fed, feed
        self.steps = 0        # steps accepted since the run's start (kept by a checkpoint)
        self.growth_accuracy: float | None = None    # of the last growth_rates: resolution()
        S, G = model.scalars, model.constraints
        scalars = [S[name] for name, _ in model.closure]
        constraints = [G[name] for _, name in model.closure]
        # the fed chute's own scalars: mdot_feed, L~ and the rate of H
        self._feed, self._relax, H_dot = (fem.Function(model.R) for _ in range(3))
        self.set_feed(0.0, relax)
        rates = {}
        if fed:               # 5c: dH/dt~ = (mdot_feed - mdot*) / L~
            scalars.append(S["H"])
            constraints.append((H_dot - (self._feed - model.mdot_density) / self._relax)
                               * model.dx)
            rates[S["H"]] = H_dot
        at_time = (lambda t: self._feed.x.array.fill(feed(t))) if feed else None
        self.integrator = Integrator(model.F, model.w, model.w_dot, scalars, constraints, rates,
                                     at_time=at_time, pivoting=model.pivoting,
                                     prefix=("granflow_fed_" if fed else "granflow_closed_")
                                     + ("5b_" if model.normal_inertia else "")
                                     + model.fixed["friction"][:3] + "_")

    # --- initial states -------------------------------------------------------------------
    def reset(self, t: float = 0.0) -> None:
        """Start a new run at time t from the current state (forgets the step history).

        The quasi-static normal balance (5a) is algebraic: a state that violates it (a changed
        hold-up, a user profile) is first made consistent by ``balance``, else a small first
        step would have to jump the volume fraction and Newton would stall.  A chute without a
        layer (no hold-up set: ``rest(H)`` or a state first) is refused, its solvers untouched."""
        H = self.model.scalar("H")
        if not (math.isfinite(H) and H > 0):
            raise ValueError(f"no layer to run: hold-up {H:g} (start with rest(H) or a state)")
        if not self.model.normal_inertia and self.normal_balance_error() > BALANCE_TOL:
            self.balance()
        self.integrator.initialize(t)
        self.steps = 0

    def normal_balance_error(self) -> float:
        """Max-norm of the normal-balance rows and the surface condition at the current state."""
        R = self.integrator.steady_residual_vector()    # these rows have no rates
        return float(max(np.max(np.abs(R[self.model.dofs["z"]])), abs(R[self.integrator.sys.n])))

    def balance(self) -> None:
        """Make the state consistent with the normal balance (5a) at its T* and H: nu at every
        node from ``ChuteModel.normal_balance``."""
        m = self.model
        nu, nu_s = m.normal_balance(np.exp(m.w.x.array[m.dofs["lnT"]]), m.xi)
        m.set_scalar("nu_s", nu_s)
        m.w.x.array[m.dofs["z"]] = np.log(nu / (m.nu0 - nu))

    def rest(self, H: float, T: float = T_REST) -> None:
        """A layer at rest: u~ = 0, uniform T* = T (default T_REST), nu from the normal balance
        with that T* (a consistent start: the normal balance is algebraic)."""
        m = self.model
        m.set_scalar("H", H)
        xi = np.linspace(0.0, 1.0, 2001)
        nu, nu_s = m.normal_balance(np.full_like(xi, T), xi)
        m.set_scalar("nu_s", nu_s)
        m.set_scalar("reaction", H + m.closures.surface_load(nu_s, m.nu0, m.fixed["k"]))  # 5b
        m.set_state(lambda x: np.interp(x, xi, nu), lambda x: 0 * x, lambda x: 0 * x + T)
        self.reset()

    def release(self, H: float, t_final: float = RELEASE_TIME) -> tuple[bool, str]:
        """Run the transient (docs/model.md §5a) from rest at hold-up H until steady or
        t_final: whether it became steady, and what it did (the state is left in the model)."""
        self.rest(H)
        peak, start = [0.0], self.model.evaluate()["depth"]

        def watch(_record) -> None:
            peak[0] = max(peak[0], self.model.evaluate()["mdot"])

        try:
            res = self.run(t_final=t_final, until_steady=True, on_step=watch,
                           policy=StepPolicy(dt_min=RELEASE_DT_MIN), max_steps=RELEASE_STEPS)
        except ConvergenceError as err:
            return False, f"fails to integrate ({err})"
        if res.steady:
            v = self.model.evaluate()
            return True, f"settles at h/d {v['depth']:.4g}, mdot* {v['mdot']:.3g}"
        return False, self.fate(peak[0], res.reason, start)

    def fate(self, peak: float, reason: str, start: float) -> str:
        """What the layer of a run that ended unsettled (``reason``: RunResult.reason) does,
        each word following from the current state's numbers, ``peak``, the largest mdot* of
        the run, and ``start``, its h/d at the start: after a runaway (h/d beyond
        RUNAWAY_DEPTH or a non-finite state) it "accelerates without bound" if it dilated
        there (h/d at least RUNAWAY_GROWTH times its start) with mdot* at its peak, else it
        "is beyond what can be followed"; "cannot be followed in time" when the time
        stepping stopped; at t_final it "arrests or stays at rest: the layer locks" only if
        mdot* < ARREST_MDOT and T* at the plane < T_REST (at most the creep of a regularized
        friction law), else it "accelerates" while mdot* is at the run's peak, else it "keeps
        flowing without settling"."""
        v = self.model.evaluate()
        state = (f"mdot* {v['mdot']:.3g} (peak {peak:.3g}), h/d {v['depth']:.4g} (from "
                 f"{start:.4g}), T* at the plane {v['T_base']:.3g} at t~ = "
                 f"{self.integrator.t:.4g}")
        if reason.startswith("runaway"):
            if not math.isfinite(v["mdot"]) or (v["depth"] >= RUNAWAY_GROWTH * start
                                               and v["mdot"] >= peak):
                return f"accelerates without bound ({state})"
            return (f"is beyond what can be followed: h/d above {RUNAWAY_DEPTH:g} ({state})")
        if reason != "t_final":
            return f"cannot be followed in time ({reason}; {state})"
        if v["mdot"] < ARREST_MDOT and v["T_base"] < T_REST:
            return f"arrests or stays at rest: the layer locks ({state})"
        if v["mdot"] >= peak:
            return f"accelerates: mdot* still rising at the end ({state})"
        return f"keeps flowing without settling ({state})"

    def set_feed(self, mdot_feed: float, relax: float | None = None) -> None:
        """Constant feed rate (fed chute) and optionally the relaxation length L~."""
        self._feed.x.array[:] = mdot_feed
        if relax is not None:
            if not relax > 0:
                raise ValueError(f"relax = {relax} must be positive")
            self._relax.x.array[:] = relax

    @property
    def feed_rate(self) -> float:
        """mdot_feed of the fed chute now."""
        return float(self._feed.x.array[0])

    @property
    def relax(self) -> float:
        """The relaxation length L~ of the fed chute."""
        return float(self._relax.x.array[0])

    # --- running --------------------------------------------------------------------------
    def observe(self) -> dict:
        """depth, holdup, mdot and the energies of the current state, and the mass drift."""
        m = self.model
        v = m.evaluate()
        b = m.budget()
        H = m.scalar("H")
        return dict(depth=v["depth"], holdup=v["holdup"], mdot=v["mdot"], T_base=v["T_base"],
                    u_surface=v["u_surface"], kinetic=b["kinetic"], thermal=b["thermal"],
                    mass_error=abs(b["mass"] - H) / H)

    def run(self, scheme: str = "bdf2", t_final: float = math.inf, until_steady: bool = True,
            steady_tol: float = 1e-9, policy: StepPolicy | None = None,
            on_step: Callable[[Record], None] | None = None, max_steps: int = 100000
            ) -> FlowResult:
        """Integrate from the current state (see Integrator.run); a layer that deepens beyond
        RUNAWAY_DEPTH or whose velocity grows without bound ends the run as "runaway"."""
        integ = self.integrator
        if scheme not in SCHEMES:         # refused before the state or the solvers change
            raise ValueError(f"scheme {scheme!r} is not one of {SCHEMES}")
        if not integ.history:
            self.reset()

        def stop() -> str | None:
            v = self.model.evaluate()
            if not (math.isfinite(v["mdot"]) and math.isfinite(v["T_base"])) \
                    or v["depth"] > RUNAWAY_DEPTH:
                return f"runaway: depth {v['depth']:.4g}, mdot* {v['mdot']:.4g} at t~ = {integ.t:.6g}"
            return None

        def counted(record: Record) -> None:
            self.steps += 1
            if on_step:
                on_step(record)

        res = integ.run(scheme, t_final, until_steady, steady_tol, policy, max_steps, counted,
                        stop)
        return FlowResult(**vars(res), values=self.model.evaluate())

    def settle(self) -> int:
        """Newton on the steady problem (rates zero) from the current state, at the current H
        (closed) or feed (fed); returns the iterations and starts a new run there."""
        self.integrator.set_rates(0.0, np.zeros(self.integrator.sys.m))
        its = self.integrator.sys.solve()
        self.reset(self.integrator.t)
        return its

    def steady_residual(self) -> float:
        """Max-norm of the steady residual at the current state (as the steady solver sees)."""
        return self.integrator.steady_residual()

    # --- stability ------------------------------------------------------------------------
    def growth_rates(self, nev: int = 6, target: float = 0.05) -> np.ndarray:
        """Rightmost eigenvalues of the current (steady) state; for a fed chute the feed is
        set to the state's own mdot*, so that the state is steady under flow-rate control.
        ``growth_accuracy`` is then the smallest |Re sigma| the solve resolves."""
        if self.fed:
            self.set_feed(self.model.evaluate()["mdot"])
        J, M = self.integrator.linearization()
        try:
            self.growth_accuracy = resolution(J, M)
            return rightmost(J, M, nev=nev, target=target)
        finally:
            J.destroy()
            M.destroy()

    # --- checkpoints ----------------------------------------------------------------------
    def save(self, path: Path | str) -> None:
        """Write the run's history (enough to continue exactly) to an .npz file, with the
        physics and numerics of the run (:func:`.metadata.run_metadata`, as JSON)."""
        m = self.model
        with deferred_interrupt():           # an interrupt waits for the file to be whole
            atomic_savez(path, **self.integrator.checkpoint(), fed=self.fed, H=m.scalar("H"),
                         feed=self.feed_rate, relax=self.relax, steps=self.steps,
                         metadata=json.dumps(run_metadata(m)))

    def load(self, path: Path | str) -> None:
        """Continue from a checkpoint written by ``save``: the same physics and numerics and
        chute (closed or fed), else ValueError listing what differs."""
        data = np.load(path)
        old, new = json.loads(str(data["metadata"])), run_metadata(self.model)
        changes = metadata_changes(old, new)
        if changes:
            mesh = [(m["cells"], m["degree"]) for m in (old, new)]
            cut = "" if mesh[0] == mesh[1] else \
                f"checkpoint of {mesh[0][0]} P{mesh[0][1]} cells, this run has {mesh[1][0]} " \
                f"P{mesh[1][1]}; "
            raise ValueError(f"{path}: {cut}other physics or numerics than this run has "
                             f"(checkpoint -> run): {', '.join(changes)}")
        if bool(data["fed"]) != self.fed:
            raise ValueError(f"{path}: checkpoint of a {'fed' if data['fed'] else 'closed'} chute")
        n, m = data["states"].shape[1], self.integrator.sys.m
        if n != m:
            raise ValueError(f"{path}: checkpoint states of {n} unknowns, this run has {m}")
        self.model.set_scalar("H", float(data["H"]))
        self.set_feed(float(data["feed"]), float(data["relax"]))
        self.integrator.restore(data["times"], data["states"], float(data["dt_next"]))
        self.steps = int(data["steps"])


def branch_stability(flow: Transient, set_state: Callable[[np.ndarray], None],
                     states: list[np.ndarray], nev: int = 4) -> list[np.ndarray]:
    """Rightmost eigenvalues at each state of a branch: ``set_state(X)`` loads a branch point
    (e.g. a continuation system's ``set``) into ``flow.model``."""
    out = []
    for X in states:
        set_state(X)
        out.append(flow.growth_rates(nev=nev))
    return out


def growth_rate(flow: Transient, set_state: Callable[[np.ndarray], None], X: np.ndarray) -> float:
    """The growth rate (rightmost Re sigma) of the branch point X, loaded by ``set_state``."""
    return float(branch_stability(flow, set_state, [X], nev=3)[0][0].real)
