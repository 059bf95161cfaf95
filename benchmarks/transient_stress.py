"""Transient stress sweep (issue 5): the longer version of tests/test_transient_stress.py.

1. Continuous energy budgets against rtol (= atol) from 1e-2 to 1e-7, BE and BDF2: the error of
   E(t) - E(t1) - int (production - dissipation + wall flux + work) dt and of the kinetic analogue
   over t~ 0-40 from rest, with steps and wall time.
2. Restarts off the algebraic normal balance: the steady state at H0 = Table 3 hold-up, H set to
   f H0 (f = 0.9 ... 1.1) and the run started with first steps 1e-8 ... 1e4 (BDF2): outcome.
3. The start matrix (rest T* = 1e-3, hot T* = 10, dense) on both planes and theories, BE and
   BDF2, 60 cells: outcome, steps, rejected steps, Newton distance of the end state, time.

Run:  .venv/bin/python benchmarks/transient_stress.py   (about 2 minutes; writes
benchmarks/TRANSIENT_STRESS.md)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from granflow_fem.chute.transient import Transient
from granflow_fem.discretize.model import ChuteModel, Discretization
from granflow_fem.core.parameters import make_parameters
from granflow_fem.solvers.timestep import StepPolicy

from dolfinx import fem

H0 = 5.610658761557587
OUT = Path(__file__).with_name("TRANSIENT_STRESS.md")


def flow_of(plane: str, theory: str, theta: float, cells: int) -> Transient:
    return Transient(ChuteModel(make_parameters(plane, theory, theta=theta),
                                Discretization(cells=cells)))


def budget_forms(m: ChuteModel) -> tuple[dict, dict]:
    th = {k: fem.form(f) for k, f in m.energy_budget.items()}
    kin = {k: fem.form(f) for k, f in m.kinetic_budget.items() if k != "rate"}
    return th, kin


def budget_sweep(lines: list[str]) -> None:
    flow = flow_of("smooth", "frictional-collisional", 15.0, 60)
    m = flow.model
    th_f, kin_f = budget_forms(m)
    lines += ["## 1. Continuous energy budgets against rtol (smooth 15 deg FC, 60 cells, "
              "t~ 0-40 from rest)", "",
              "Error = max_k |Y(t_k) - Y(t_1) - trapezoid of the source| / max_k |Y(t_k) - "
              "Y(t_1)|; Y = thermal E or kinetic K. Expected order in rtol p/(p+1).", "",
              "| scheme | rtol | steps | rejected | thermal error | kinetic error | wall s |",
              "|---|---|---|---|---|---|---|"]
    orders = {}
    for scheme in ("bdf2", "be"):
        errs = []
        for rtol in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
            if scheme == "be" and rtol < 1e-6:
                continue          # BE needs ~5000 steps at 1e-7
            t, E, K, SE, SK = [], [], [], [], []

            def rec(r):
                n = flow.integrator.sys.n
                m.w_dot.x.array[:n] = flow.integrator.last_rate[:n]
                a = {k: fem.assemble_scalar(f) for k, f in th_f.items()}
                b = {k: fem.assemble_scalar(f) for k, f in kin_f.items()}
                o = flow.observe()
                t.append(r.t), E.append(o["thermal"]), K.append(o["kinetic"])
                SE.append(a["production"] - a["dissipation"] + a["wall_flux"] + a["work"])
                SK.append(b["gravity"] - b["dissipation"] - b["wall"] + b["surface"])

            flow.rest(H0)
            res = flow.run(scheme, t_final=40.0, until_steady=False, on_step=rec,
                           policy=StepPolicy(rtol=rtol, atol=rtol), max_steps=20000)
            tt = np.array(t)

            def err(Y, S):
                Y, S = np.array(Y), np.array(S)
                i = np.concatenate([[0.0], np.cumsum(0.5 * (S[1:] + S[:-1]) * np.diff(tt))])
                return float(np.max(np.abs(Y - Y[0] - i)) / np.max(np.abs(Y - Y[0])))

            e = (err(E, SE), err(K, SK))
            errs.append((rtol, *e))
            lines.append(f"| {scheme} | {rtol:g} | {res.steps} | {res.rejected_steps} | "
                         f"{e[0]:.2e} | {e[1]:.2e} | {res.wall_time_s:.2f} |")
            print(lines[-1], flush=True)
        r = np.log10([x[0] for x in errs])
        orders[scheme] = [float(np.polyfit(r, np.log10([x[k] for x in errs]), 1)[0])
                          for k in (1, 2)]
    lines += ["", "Fitted order in rtol (thermal / kinetic): "
              + "; ".join(f"{s} {o[0]:.2f} / {o[1]:.2f} (expected {p:.2f})"
                          for (s, o), p in zip(orders.items(), (2 / 3, 1 / 2))), ""]


def restart_map(lines: list[str]) -> None:
    flow = flow_of("smooth", "frictional-collisional", 15.0, 60)
    flow.rest(H0)
    assert flow.run("bdf2").steady
    X = flow.integrator.sys.get()
    factors = (0.9, 0.98, 0.999, 1.001, 1.02, 1.1)
    dts = (1e-8, 1e-6, 1e-5, 1e-4, 1e-2, 1.0, 1e2, 1e4)
    lines += ["## 2. Restarts off the normal balance (steady state at H0, H := f H0, BDF2)", "",
              "Cell: steps (+rejected) to steady, or the reason the run ended.", "",
              "| f \\ first dt | " + " | ".join(f"{d:g}" for d in dts) + " |",
              "|---" * (len(dts) + 1) + "|"]
    for f in factors:
        row = []
        for dt in dts:
            flow.integrator.sys.set(X)
            flow.model.set_scalar("H", f * H0)
            flow.reset()
            res = flow.run("bdf2", policy=StepPolicy(dt=dt, dt_max=1e6), max_steps=3000)
            row.append(f"{res.steps} (+{res.rejected_steps})" if res.steady else
                       ("dt_min at t=0" if res.reason.startswith("step size") and res.steps == 0
                        else res.reason))
        lines.append(f"| {f:g} | " + " | ".join(row) + " |")
        print(lines[-1], flush=True)
    lines.append("")


def start_matrix(lines: list[str]) -> None:
    configs = [("smooth", "frictional-collisional", 15.0, H0), ("smooth", "collisional", 15.0, H0),
               ("rough", "frictional-collisional", 19.5, 1.2), ("rough", "collisional", 19.5, 1.2)]
    lines += ["## 3. Far-from-equilibrium starts (60 cells)", "",
              "rest: T* = 1e-3; hot: T* = 10; dense: nu = 0.999 nu0 with T* from the normal "
              "balance (collisional) or T* = 1e-6 frictionally packed (frictional-collisional).",
              "", "| plane | theory | start | scheme | outcome | steps | rejected | t~ end | "
              "mdot* | Newton distance | mass error | wall s |", "|---" * 12 + "|"]
    for plane, theory, theta, H in configs:
        flow = flow_of(plane, theory, theta, 60)
        m = flow.model
        for start in ("rest", "hot", "dense"):
            for scheme in ("bdf2", "be"):
                if start == "rest":
                    flow.rest(H)
                elif start == "hot":
                    flow.rest(H, T=10.0)
                elif m.params.p_f > 0:
                    flow.rest(H, T=1e-6)
                else:
                    nu = 0.999 * m.nu0
                    W = m.closures.surface_load(nu, m.nu0, m.params.k_surface)
                    f1 = m.closures.f1(nu, m.nu0)
                    m.set_scalar("H", H)
                    m.set_scalar("nu_s", nu)
                    m.set_state(lambda x: 0 * x + nu, lambda x: 0 * x,
                                lambda x: (H * (1 - x) + W) / f1)
                    flow.reset()
                worst = [0.0]

                def rec(r):
                    worst[0] = max(worst[0], flow.observe()["mass_error"])

                res = flow.run(scheme, on_step=rec, max_steps=20000)
                o = flow.observe()
                d = flow.integrator.steady_distance()
                lines.append(f"| {plane} | {theory} | {start} | {scheme} | {res.reason} | "
                             f"{res.steps} | {res.rejected_steps} | {res.t_final:.4g} | "
                             f"{o['mdot']:.8g} | {d:.1e} | {worst[0]:.1e} | "
                             f"{res.wall_time_s:.2f} |")
                print(lines[-1], flush=True)
    lines.append("")


def main() -> int:
    start = time.perf_counter()
    lines = ["# Transient stress sweep", "",
             "Generated by `benchmarks/transient_stress.py` (issue 5, stress tests; the asserted "
             "subset is `tests/test_transient_stress.py`). Wall times are from a shared "
             "2-core machine.", ""]
    budget_sweep(lines)
    restart_map(lines)
    start_matrix(lines)
    lines += ["## Notes", "",
              "- Section 1: the closure error is the time-stepping error (the discrete identity "
              "itself closes to the Newton tolerance at every step); BDF2 needs 3-10x fewer steps "
              "than BE for the same error.",
              "- Section 2: a first step too small for the jump of the algebraic normal balance "
              "fails at t = 0 (the 1/dt rows dominate Newton's line-search merit function, and "
              "shrinking the step cannot help an algebraic equation); there is no consistent "
              "initialization. The default first step 1e-3 works in every row.",
              "- Section 2, row 0.9, first dt 1: before the line-search fix in "
              "BorderedSystem.solve this run accepted a stalled Newton solve (the predictor, "
              "residual 6e3) and blew up.",
              "- Section 3: hot frictional-collisional starts are limited by Newton (iterations "
              "> max_newton) while the layer collapses and friction engages, not by the error "
              "estimate.", ""]
    lines.append(f"Total {time.perf_counter() - start:.0f} s.")
    OUT.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
