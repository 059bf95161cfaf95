"""``granflow steady``: the steady state at a given depth or hold-up, from a cold start (with
--tol on a mesh chosen for the accuracy); the steady state of ``granflow stability`` too."""

from __future__ import annotations

import argparse
import math
import time

from ..core.errors import ConvergenceError, NoSteadyState
from ..core.parameters import BRANCH_COLUMNS
from ..io.console import Progress, emit
from .options import (EXIT_DONE, Failed, _check, _closures, _finite, _interrupted, _params,
                      _subcommand)


def add_arguments(sub: argparse._SubParsersAction) -> None:
    """The steady subcommand's parser."""
    p = _subcommand(sub, run, "steady", "steady state at a given depth or hold-up",
                    "Steady fully developed flow at a given depth h/d or hold-up H, found from a "
                    "cold start by continuation from a thin layer.", mesh=True)
    grp = p.add_argument_group("target (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H (mass per unit area / (rho_p d))")
    p.add_argument("--near-mdot", type=float, help="where several steady states share the target, "
                   "pick the one with mdot* nearest this value (default: the first one met on "
                   "the branch from a thin layer)")
    p.add_argument("--profiles", action="store_true", help="include the profiles in the JSON "
                   "document (with --json only)")
    p.add_argument("--tol", type=float, help="relative accuracy of mdot*: the cells are chosen "
                   "(doubled from 25 until two meshes agree to REL; overrides --cells) and the "
                   "JSON reports error_estimate")


def _steady_state(args: argparse.Namespace, check: tuple = ()):
    """The chute and its steady state at --depth or --holdup (exactly one), from a cold start;
    ``check`` are extra (condition, message) input checks.  Raises Failed when not found."""
    from ..chute.refine import solve_to_tolerance
    from ..chute.steady import SteadyStates
    from ..discretize.model import Discretization

    _check((args.depth is None) != (args.holdup is None), "give exactly one of --depth and "
           "--holdup")
    for bad, message in check:
        _check(not bad, message)
    parameter = "depth" if args.depth is not None else "H"
    target = args.depth if args.depth is not None else args.holdup
    tol = getattr(args, "tol", None)
    _check(tol is None or (math.isfinite(tol) and 0 < tol < 1), f"tol = {tol} must be in (0, 1)")
    try:
        if tol is not None:          # the mesh is chosen to meet the tolerance on mdot*
            with Progress().ticking(f"{args.command}: solving to tol {tol:g}"):
                return solve_to_tolerance(_params(args), parameter, target, tol,
                                          args.near_mdot, args.degree, closures=_closures(args))
        chute = SteadyStates(_params(args), Discretization(cells=args.cells, degree=args.degree),
                      closures=_closures(args))
        with Progress().ticking(f"{args.command}: solving on {args.cells} cells"):
            return chute, chute.solve(parameter, target, near_mdot=args.near_mdot)
    except (NoSteadyState, ConvergenceError) as err:
        if _interrupted(err):
            raise KeyboardInterrupt from err
        raise Failed(str(err), {"converged": False, "reason": str(err)}) from err


def run(args: argparse.Namespace) -> int:
    """Solve and print the steady state: its values, the states found at the target and with
    --profiles its profiles."""
    t0 = time.perf_counter()
    _check(not args.profiles or args.json, "--profiles: the profiles are part of the JSON "
           "document; give --json too")
    chute, sol = _steady_state(args)
    out = dict(sol.values, converged=True, newton_iterations=sol.newton_iterations,
               solution_index=sol.index,
               solutions_found=[{k: c[k] for k in ("depth", "holdup", "mdot")}
                                for c in sol.candidates],
               theory=(args.theory or "frictional-collisional") if args.p_f is None
               else f"p_f={args.p_f}",
               friction=args.friction, closures=chute.closures.metadata(),
               cells=chute.model.disc.cells, degree=args.degree,
               error_estimate=sol.error_estimate, wall_time_s=time.perf_counter() - t0)
    _finite(out, BRANCH_COLUMNS, "steady state")
    if args.profiles:
        prof = chute.model.profiles()
        out["profiles"] = {"y_over_h": prof["y_over_h"], "nu": prof["nu"],
                           "u_star": prof["u_star"], "T_star": prof["T"],
                           "normal_stress_collisional": prof["normal_stress_collisional"],
                           "normal_stress_frictional": prof["normal_stress_frictional"]}
    emit(out, args.json)
    return EXIT_DONE

