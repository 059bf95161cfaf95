"""``granflow haff`` and ``granflow locked``: the paper's analytic results, Haff's
high-density theory (section 3) and the explicit locked-flow solution (Appendix A9-A22)."""

from __future__ import annotations

import argparse
import math

from ..core.errors import ParameterError
from ..io.console import emit
from .options import EXIT_DONE, Failed, _check, _finite, _params, _subcommand


def add_arguments(sub: argparse._SubParsersAction) -> None:
    """The haff and locked subcommands' parsers."""
    _subcommand(sub, haff, "haff", "Haff's high-density theory (paper section 3)",
                "Case, limiting inclination theta0 (eq. 32), depth (eq. 30) and the constants "
                "L, M, l, m of eqs. (25), (28).", theory=False)
    p = _subcommand(sub, locked, "locked", "explicit locked-flow solution (Appendix A9-A22)",
                    "The paper's explicit solution for dense 'locked' flow with the Table-2 "
                    "(g0 >> 1) functions.", theory=False)
    p.add_argument("--depth", type=float, required=True, help="layer depth h/d")


def haff(args: argparse.Namespace) -> int:
    """Print the case, theta0, the depth and the constants of Haff's theory."""
    from ..physics.analytic import haff

    p = _params(args)
    _check(p.specularity > 0, "specularity = 0: Haff's wall condition (eq. 28) divides by the "
           "specularity; give a positive value")
    out = haff(p)
    if out["case"] is None:
        cases = []
        if out["theta0_deg"] is not None:
            low = math.degrees(math.atan(math.sqrt(out["l"] / out["m"])))
            cases.append(f"Case 1 needs {low:.4g} < theta < theta0 = {out['theta0_deg']:.4g} "
                         "deg (inequality 31, eq. 32)")
        if out["case2_range_deg"] is not None:
            lo, hi = out["case2_range_deg"]
            cases.append(f"Case 2 needs {lo:.4g} < theta < {hi:.4g} deg (inequality 35)")
        reason = (f"no solution of Haff's theory at theta = {p.theta:g} deg: "
                  + ("; ".join(cases) or "neither case has a range"))
        raise Failed(reason, dict(out, reason=reason))
    emit(out, args.json)
    return EXIT_DONE


def locked(args: argparse.Namespace) -> int:
    """Print the explicit locked-flow solution at --depth."""
    from ..physics.analytic import locked_flow

    _check(args.depth is not None, "give --depth")
    try:
        out = locked_flow(_params(args), args.depth)
    except (ValueError, ArithmeticError) as err:
        if isinstance(err, ParameterError):
            raise
        # a physical outcome (the layer cannot lock at these parameters): no result, exit 1
        raise Failed(str(err) if "no locked flow" in str(err) else
                     f"no locked-flow solution at h/d = {args.depth:g} (the explicit formulas "
                     f"break down: {err})", {"reason": str(err)}) from None
    _finite(out, ("mdot", "T_base", "u_slip", "u_surface", "nu_mean"), "locked flow")
    emit(out, args.json)
    return EXIT_DONE
