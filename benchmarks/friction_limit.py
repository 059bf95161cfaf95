"""The exact (eps -> 0, mesh -> 0) Coulomb model and the error of each friction law (issue 9).

Run ``.venv/bin/python benchmarks/friction_limit.py`` (about 3 minutes); writes
``benchmarks/FRICTION.md`` and ``benchmarks/friction.json``.

1. Table 3 (smooth plane, 15 deg, frictional-collisional, h/d = 9.89): mdot*, u_L*, u_sl*, T0*
   for the inverse law at eps = 1e-3 ... 1e-8 and the regularized law at eps = 1e-4 / 2 / 4, on
   P2 meshes of 200 (the default), 400, 800 and 1600 cells.  A new eps is reached by Newton
   from the state at the previous one (depth held).  The limit eps -> 0 at each mesh is the
   inverse law at eps = 1e-8 (its error is O(eps^2): about 1e-13 there) and is checked against
   a Richardson extrapolation of the regularized law (first order); the limit mesh -> 0 is the
   Richardson extrapolation of the 800/1600 pair with the order observed on 400/800/1600.
   Reported: the exact values, and at the defaults the discretization error (default mesh
   vs mesh -> 0, both at eps -> 0) and the regularization error C eps^2 of the default eps,
   with C from the eps = 1e-4 / 5e-5 pair (the differences below eps = 1e-6 are under the
   Newton tolerance), and how far halving eps moves the default answer.
2. Fig 7a (h/d 1 -> 30): folds in h/d and mdot* extrema, the number of continuation points and
   the wall time (best of two runs) for the inverse law at every eps from 1e-3 to 1e-8 and the
   regularized law at its default, on 200 cells; the eps -> 0 values at 400 and 800 cells for
   the mesh limit (Richardson on 400/800 with the order of 200/400/800).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.solvers.continuation import Event, Point
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import DEFAULT_EPS, make_parameters

HERE = Path(__file__).parent
DEPTH = 9.89
KEYS = ("mdot", "u_surface", "u_slip", "T_base")
MESHES = (200, 400, 800, 1600)
EPS_INVERSE = (1e-3, 1e-4, 5e-5, 1e-5, 1e-6, 1e-7, 1e-8)
EPS_REG = (1e-4, 5e-5, 2.5e-5)
DEFAULT_CELLS = Discretization().cells


def table3_sweep(friction: str, cells: int, eps_list) -> dict[float, dict]:
    """Table 3 quantities at each eps (from the first by Newton at the fixed depth)."""
    chute = SteadyStates(make_parameters(friction=friction, eps=eps_list[0]), Discretization(cells=cells))
    chute.solve("depth", DEPTH)
    sys_, cont = chute.system("depth")
    out = {}
    for eps in eps_list:
        chute.model.set_scalar("eps", eps)
        cont.solve_at(sys_.get(), DEPTH)
        v = chute.model.evaluate()
        out[eps] = {k: float(v[k]) for k in KEYS}
    return out


def richardson(coarse: float, fine: float, order: float, ratio: float = 2.0) -> float:
    return fine + (fine - coarse) / (ratio**order - 1.0)


def observed_order(a: float, b: float, c: float, ratio: float = 2.0) -> float:
    """Order p from three values at h, h/ratio, h/ratio^2."""
    return math.log(abs(a - b) / abs(b - c)) / math.log(ratio)


def second_order(by_eps: dict, key: str) -> float:
    """C of f(eps) = f(0) + C eps^2 from the eps = 1e-4 and 5e-5 values."""
    return (by_eps[1e-4][key] - by_eps[5e-5][key]) / (1e-4**2 - 5e-5**2)


def fig7a(friction: str, eps: float, cells: int = DEFAULT_CELLS, repeats: int = 3) -> dict:
    best = None
    for _ in range(repeats):
        chute = SteadyStates(make_parameters(friction=friction, eps=eps), Discretization(cells=cells))
        t0 = time.perf_counter()
        points, events = 0, []
        for item in chute.branch(1.0, 30.0):
            if isinstance(item, Point):
                points += 1
            elif isinstance(item, Event) and item.kind in ("fold", "max", "min"):
                events.append((item.kind, item.point.values["depth"], item.point.values["mdot"]))
        elapsed = time.perf_counter() - t0
        if best is None or elapsed < best["time_s"]:
            folds = sorted((d for k, d, _ in events if k == "fold"), reverse=True)
            best = {"time_s": elapsed, "points": points, "folds": folds,
                    "mdot_max": max(m for k, _, m in events if k == "max"),
                    "mdot_min": min(m for k, _, m in events if k == "min")}
    return best


def main() -> None:
    t_start = time.perf_counter()
    load = os.getloadavg()
    results: dict = {"load_average": load}

    # --- 1. Table 3 -------------------------------------------------------------------------
    inv = {n: table3_sweep("inverse", n, EPS_INVERSE) for n in MESHES}
    reg = table3_sweep("regularized", DEFAULT_CELLS, EPS_REG)
    limit_eps = {n: inv[n][EPS_INVERSE[-1]] for n in MESHES}      # eps -> 0 at each mesh
    exact, order = {}, {}
    for k in KEYS:
        a, b, c = (limit_eps[n][k] for n in MESHES[1:])
        order[k] = observed_order(a, b, c)
        exact[k] = richardson(b, c, order[k])
    reg_limit = {k: richardson(reg[EPS_REG[1]][k], reg[EPS_REG[2]][k], 1.0) for k in KEYS}
    default = inv[DEFAULT_CELLS][DEFAULT_EPS["inverse"]]
    half = table3_sweep("inverse", DEFAULT_CELLS, (DEFAULT_EPS["inverse"] / 2,))
    rel = lambda a, b: abs(a - b) / abs(b)                        # noqa: E731
    table3 = {
        "exact": exact, "mesh_order": order, "regularized_richardson_eps0": reg_limit,
        "inverse_eps0_default_mesh": limit_eps[DEFAULT_CELLS],
        "default": default,
        "error_total": {k: rel(default[k], exact[k]) for k in KEYS},
        "error_discretization": {k: rel(limit_eps[DEFAULT_CELLS][k], exact[k]) for k in KEYS},
        "error_regularization": {k: abs(second_order(inv[DEFAULT_CELLS], k))
                                 * DEFAULT_EPS["inverse"] ** 2 / abs(exact[k]) for k in KEYS},
        "halving_eps_moves": {k: rel(half[DEFAULT_EPS["inverse"] / 2][k], default[k]) for k in KEYS},
        "regularized_default_error": {k: rel(reg[EPS_REG[0]][k], exact[k]) for k in KEYS},
        "inverse_by_eps": {str(e): inv[DEFAULT_CELLS][e] for e in EPS_INVERSE},
        "regularized_by_eps": {str(e): reg[e] for e in EPS_REG},
    }
    results["table3"] = table3

    # --- 2. Fig 7a ---------------------------------------------------------------------------
    branches = {f"inverse {e:g}": fig7a("inverse", e) for e in EPS_INVERSE if e != 5e-5}
    branches["regularized 0.0001"] = fig7a("regularized", DEFAULT_EPS["regularized"])
    fine = {n: fig7a("inverse", EPS_INVERSE[-1], n, repeats=1) for n in (400, 800)}
    seq = [branches[f"inverse {EPS_INVERSE[-1]:g}"], fine[400], fine[800]]
    quantities = {"fold_upper": lambda b: b["folds"][0], "fold_lower": lambda b: b["folds"][1],
                  "mdot_max": lambda b: b["mdot_max"], "mdot_min": lambda b: b["mdot_min"]}
    fig_exact = {}
    for name, get in quantities.items():
        a, b, c = (get(s) for s in seq)
        p = observed_order(a, b, c) if abs(b - c) > 0 else 4.0
        fig_exact[name] = richardson(b, c, min(max(p, 1.0), 6.0))
    default_branch = branches[f"inverse {DEFAULT_EPS['inverse']:g}"]
    results["fig7a"] = {"branches": branches, "exact": fig_exact,
                        "error_default": {n: rel(g(default_branch), fig_exact[n])
                                          for n, g in quantities.items()},
                        "error_regularized": {n: rel(g(branches["regularized 0.0001"]),
                                                     fig_exact[n]) for n, g in quantities.items()}}
    results["wall_time_s"] = time.perf_counter() - t_start
    (HERE / "friction.json").write_text(json.dumps(results, indent=2))
    write_report(results)


def write_report(r: dict) -> None:
    t3, f7 = r["table3"], r["fig7a"]
    names = {"mdot": "mdot*", "u_surface": "u_L*", "u_slip": "u_sl*", "T_base": "T0*"}
    lines = [
        "# The exact Coulomb model and the error of each friction law",
        "",
        f"Generated by `benchmarks/friction_limit.py` in {r['wall_time_s']:.0f} s (load average "
        f"{r['load_average'][0]:.1f} at the start; 2 cores).  Smooth plane, 15 deg, "
        "frictional-collisional, P2 on the default graded mesh.",
        "",
        "## Table 3 (h/d = 9.89)",
        "",
        "Exact = eps -> 0 (inverse law at eps = 1e-8, O(eps^2) error ~1e-13) and mesh -> 0 "
        "(Richardson on 800/1600 cells with the observed order).  Errors are relative.",
        "",
        "| quantity | exact | mesh order | default (200 cells, eps 1e-6) | total error | "
        "discretization | regularization (C eps^2) | halving eps moves | regularized law "
        "(eps 1e-4) error |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, label in names.items():
        lines.append(
            f"| {label} | {t3['exact'][k]:.10f} | {t3['mesh_order'][k]:.2f} | "
            f"{t3['default'][k]:.10f} | {t3['error_total'][k]:.1e} | "
            f"{t3['error_discretization'][k]:.1e} | {t3['error_regularization'][k]:.1e} | "
            f"{t3['halving_eps_moves'][k]:.1e} | {t3['regularized_default_error'][k]:.1e} |")
    lines += ["", "The eps -> 0 limit on the default mesh, two ways: inverse law at eps = 1e-8, "
              "and the regularized law Richardson-extrapolated (first order) from eps = 5e-5, "
              "2.5e-5:", "",
              "| quantity | inverse, eps 1e-8 | regularized, Richardson | difference |",
              "|---|---|---|---|"]
    for k, label in names.items():
        a, b = t3["inverse_eps0_default_mesh"][k], t3["regularized_richardson_eps0"][k]
        lines.append(f"| {label} | {a:.10f} | {b:.10f} | {abs(a - b) / abs(a):.1e} |")
    lines += ["", "mdot* of the inverse law against eps on the default mesh (error O(eps^2)):", "",
              "| eps | mdot* | minus eps -> 0 |", "|---|---|---|"]
    ref = t3["inverse_eps0_default_mesh"]["mdot"]
    for e, v in t3["inverse_by_eps"].items():
        lines.append(f"| {float(e):g} | {v['mdot']:.10f} | {v['mdot'] - ref:.2e} |")
    lines += ["", "## Fig 7a (h/d 1 -> 30, 200 cells)", "",
              "| law, eps | points | time [s] | points, time / eps 1e-4 | upper fold h/d | "
              "lower fold h/d | mdot* max | mdot* min |", "|---|---|---|---|---|---|---|---|"]
    ref = f7["branches"]["inverse 0.0001"]
    for name, b in f7["branches"].items():
        lines.append(f"| {name} | {b['points']} | {b['time_s']:.2f} | "
                     f"{b['points'] / ref['points']:.2f}, {b['time_s'] / ref['time_s']:.2f} | "
                     f"{b['folds'][0]:.9f} | {b['folds'][1]:.9f} | {b['mdot_max']:.9f} | "
                     f"{b['mdot_min']:.9f} |")
    ex = f7["exact"]
    lines.append(f"| exact (eps -> 0, mesh -> 0) | | | | {ex['fold_upper']:.9f} | "
                 f"{ex['fold_lower']:.9f} | {ex['mdot_max']:.9f} | {ex['mdot_min']:.9f} |")
    lines += ["", "| relative error | upper fold | lower fold | mdot* max | mdot* min |",
              "|---|---|---|---|---|"]
    for label, errs in (("inverse (default)", f7["error_default"]),
                        ("regularized eps 1e-4", f7["error_regularized"])):
        lines.append(f"| {label} | " + " | ".join(f"{errs[n]:.1e}" for n in
                                                  ("fold_upper", "fold_lower", "mdot_max",
                                                   "mdot_min")) + " |")
    (HERE / "FRICTION.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
