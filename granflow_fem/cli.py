"""The ``granflow`` command line: steady states, Haff's analytic theory, explicit locked flow."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from .params import UNITS, ParameterError, make_parameters

# parameter overrides: option name -> (Parameters field, help)
_OVERRIDES = {
    "theta": ("theta", "inclination of the plane [deg]"),
    "e": ("e", "particle-particle restitution coefficient"),
    "e-w": ("e_w", "particle-wall restitution coefficient"),
    "phi": ("phi", "internal friction angle [deg]"),
    "delta": ("delta", "wall friction angle [deg]"),
    "specularity": ("specularity", "specularity phi' of wall collisions"),
    "nu0": ("nu0", "maximum volume fraction"),
    "nu-min": ("nu_min", "volume fraction where friction sets in"),
    "rho-p": ("rho_p", "particle density [g/cm^3, or kg/m^3 with --units si]"),
    "d": ("d", "particle diameter [cm, or m with --units si]"),
    "Fr": ("Fr", "frictional stress coefficient of eq. 14 [g/(cm s^2), or Pa with --units si]"),
    "p": ("p", "exponent p of eq. 14"),
    "n": ("n", "exponent n of eq. 14"),
    "g": ("g", "gravity [cm/s^2, or m/s^2 with --units si]"),
    "pf": ("p_f", "scale of the frictional stresses (0 collisional, 1 frictional-collisional)"),
    "k-surface": ("k_surface", "exponent k of the free-surface load (pi/6)(nu_s/nu0)^k"),
    "eps": ("eps", "regularization of the Coulomb friction law (shear-rate units)"),
}


def _parameter_options(p: argparse.ArgumentParser, theory: bool = True) -> None:
    g = p.add_argument_group("physical parameters (defaults: the paper's Table 1)")
    g.add_argument("--plane", choices=["smooth", "rough"], default="smooth",
                   help="parameter set of Table 1 (default smooth)")
    if theory:
        g.add_argument("--theory", choices=["collisional", "frictional-collisional"],
                       default="frictional-collisional", help="p_f = 0 or 1 (default %(default)s)")
    g.add_argument("--units", choices=sorted(UNITS), default="cgs",
                   help="units of the dimensional overrides rho_p, d, Fr, g (default cgs)")
    for opt, (name, text) in _OVERRIDES.items():
        if opt == "pf" and not theory:
            continue
        g.add_argument(f"--{opt}", dest=name, type=float, default=15.0 if name == "theta" else None,
                       help=text + (" (default 15)" if name == "theta" else ""))


def _params(args: argparse.Namespace):
    over = {name: getattr(args, name, None) for _, (name, _) in _OVERRIDES.items()}
    return make_parameters(args.plane, getattr(args, "theory", None), args.units, **over)


def _clean(obj):
    """JSON-safe: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _emit(result: dict, as_json: bool) -> None:
    result = _clean(result)
    if as_json:
        print(json.dumps(result, indent=2))
        return
    for key, val in result.items():
        if key != "profiles":
            print(f"{key:>18}: {val}")


def cmd_steady(args: argparse.Namespace) -> int:
    from .chute import Chute, NoSteadyState
    from .model import Discretization
    from .solver import ConvergenceError

    if (args.depth is None) == (args.holdup is None):
        raise ParameterError("give exactly one of --depth and --holdup")
    target = args.depth if args.depth is not None else args.holdup
    if not (math.isfinite(target) and target > 0):
        raise ParameterError(f"{'depth' if args.depth is not None else 'holdup'} = {target} "
                             "must be positive")
    params = _params(args)
    t0 = time.perf_counter()
    chute = Chute(params, Discretization(cells=args.cells, degree=args.degree))
    try:
        sol = chute.solve("depth" if args.depth is not None else "H", target,
                          near_mdot=args.near_mdot)
    except (NoSteadyState, ConvergenceError) as err:
        if args.json:
            _emit({"converged": False, "reason": str(err)}, True)
        print(f"granflow steady: {err}", file=sys.stderr)
        return 1
    out = dict(sol.values, converged=True, newton_iterations=sol.newton_iterations,
               solution_index=sol.index,
               solutions_found=[{k: c[k] for k in ("depth", "holdup", "mdot")} for c in sol.candidates],
               theory=args.theory if args.p_f is None else f"p_f={args.p_f}",
               cells=args.cells, degree=args.degree, wall_time_s=time.perf_counter() - t0)
    if args.profiles:
        prof = chute.model.profiles()
        out["profiles"] = {"y_over_h": prof["y_over_h"], "nu": prof["nu"], "u_star": prof["u_star"],
                           "T_star": prof["T"],
                           "normal_stress_collisional": prof["normal_stress_collisional"],
                           "normal_stress_frictional": prof["normal_stress_frictional"]}
    _emit(out, args.json)
    return 0


BRANCH_COLUMNS = ("depth", "holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean",
                  "nu_surface")


def cmd_branch(args: argparse.Namespace) -> int:
    from .chute import Chute
    from .continuation import Event, progress
    from .model import Discretization
    from .solver import ConvergenceError

    params = _params(args)
    chute = Chute(params, Discretization(cells=args.cells, degree=args.degree))
    folds, extrema, count = [], [], 0
    status, reason = 0, None
    t0 = time.perf_counter()
    with open(args.out, "w") as csv:  # each point is written and flushed as it is found
        csv.write(",".join(BRANCH_COLUMNS) + ",newton_iterations\n")
        try:
            for item in chute.branch(args.lower, args.upper):
                if isinstance(item, Event):
                    v = item.point.values
                    if item.kind == "fold":
                        folds.append({k: v[k] for k in ("depth", "mdot", "holdup")})
                    elif item.name == "mdot":
                        extrema.append({"kind": item.kind, "depth": v["depth"], "mdot": v["mdot"]})
                    continue
                v = item.values
                csv.write(",".join(f"{float(v[k]):.12g}" for k in BRANCH_COLUMNS)
                          + f",{item.newton_its}\n")
                csv.flush()
                count += 1
                progress(f"branch: {count} points, h/d = {v['depth']:.4f}, mdot* = {v['mdot']:.4f}, "
                         f"folds {len(folds)}, {time.perf_counter() - t0:.1f} s")
        except (ConvergenceError, KeyboardInterrupt) as err:
            status, reason = 1, str(err) or "interrupted"
            print(f"\ngranflow branch: stopped early: {reason}; {count} points kept in {args.out}",
                  file=sys.stderr)
    progress("")
    summary = {"points": count, "folds": folds, "mdot_extrema": extrema, "out": args.out,
               "completed": status == 0, "wall_time_s": time.perf_counter() - t0}
    if reason:
        summary["reason"] = reason
    if args.json:
        _emit(summary, True)
    else:
        print(f"{count} points written to {args.out}; folds at h/d = "
              f"{[round(f['depth'], 6) for f in folds]}; mdot* extrema "
              f"{[(e['kind'], round(e['mdot'], 6)) for e in extrema]}")
    return status


def cmd_haff(args: argparse.Namespace) -> int:
    from .analytic import haff
    _emit(haff(_params(args)), args.json)
    return 0


def cmd_locked(args: argparse.Namespace) -> int:
    from .analytic import locked_flow
    if not (math.isfinite(args.depth) and args.depth > 0):
        raise ParameterError(f"depth = {args.depth} must be positive")
    _emit(locked_flow(_params(args), args.depth), args.json)
    return 0


def _subcommand(sub, func, name: str, help: str, description: str, theory: bool = True,
                mesh: bool = False) -> argparse.ArgumentParser:
    """A subcommand with the parameter options, --json and (if asked) the mesh options."""
    p = sub.add_parser(name, help=help, description=description)
    _parameter_options(p, theory)
    if mesh:
        p.add_argument("--cells", type=int, default=200, help="cells in the mass coordinate")
        p.add_argument("--degree", type=int, default=2, choices=[1, 2, 3], help="Lagrange degree")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granflow",
        description="Fully developed granular flow down an inclined plane (Anderson & Jackson "
                    "1992): finite-element steady states, Haff's analytic theory and the "
                    "explicit locked-flow solution. Results are dimensionless as in the paper: "
                    "depth h/d, hold-up H = mass per area/(rho_p d), mdot* = mdot/(rho_p "
                    "sqrt(g d^3)), u* = u/sqrt(g h sin theta), T* = T/(g d cos theta).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = _subcommand(sub, cmd_steady, "steady", "steady state at a given depth or hold-up",
                    "Steady fully developed flow at a given depth h/d or hold-up H, found from a "
                    "cold start by continuation from a thin layer.", mesh=True)
    grp = p.add_argument_group("target (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H (mass per unit area / (rho_p d))")
    p.add_argument("--near-mdot", type=float, help="where several steady states share the target, "
                   "pick the one with mdot* nearest this value (default: the first one met on "
                   "the branch from a thin layer)")
    p.add_argument("--profiles", action="store_true", help="include the profiles in the output")

    p = _subcommand(sub, cmd_branch, "branch", "steady branch mdot* vs depth by arclength "
                    "continuation", "The steady branch from h/d = FROM upward, through its "
                    "folds, until h/d leaves [FROM, TO]; each point is written to the CSV as it "
                    "is found (an interrupted run keeps them).", mesh=True)
    p.add_argument("--from", dest="lower", type=float, default=1.0, help="first depth h/d (default 1)")
    p.add_argument("--to", dest="upper", type=float, default=30.0, help="last depth h/d (default 30)")
    p.add_argument("--out", default="branch.csv", help="CSV file (default branch.csv)")

    _subcommand(sub, cmd_haff, "haff", "Haff's high-density theory (paper section 3)",
                "Case, limiting inclination theta0 (eq. 32), depth (eq. 30) and the constants "
                "L, M, l, m of eqs. (25), (28).", theory=False)
    p = _subcommand(sub, cmd_locked, "locked", "explicit locked-flow solution (Appendix A9-A22)",
                    "The paper's explicit solution for dense 'locked' flow with the Table-2 "
                    "(g0 >> 1) functions.", theory=False)
    p.add_argument("--depth", type=float, required=True, help="layer depth h/d")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ParameterError as err:
        print(f"granflow {args.command}: error: {err}", file=sys.stderr)
        return 2
    except ValueError as err:  # validation in the solvers and the analytic parts
        print(f"granflow {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
