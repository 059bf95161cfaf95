"""``granflow stability``: the rightmost eigenvalues (growth rates) of a steady state, of the
closed chute or of the fed chute."""

from __future__ import annotations

import argparse

import numpy as np

from ..core.errors import ParameterError
from ..io.console import Progress, emit
from .options import EXIT_DONE, Failed, _finite, _interrupted, _subcommand
from .steady import _steady_state


def add_arguments(sub: argparse._SubParsersAction) -> None:
    """The stability subcommand's parser."""
    p = _subcommand(sub, run, "stability", "linear stability of a steady state",
                    "Rightmost eigenvalues sigma of J x = -sigma M x (J = dF/dw, M = dF/dw_dot "
                    "of the same residual) at the steady state, by SLEPc shift-invert; growth "
                    "rates in units sqrt(g cos theta/d). Closed chute (fixed H) by default, "
                    "the fed chute of docs/model.md §5c with --relax.", mesh=True)
    grp = p.add_argument_group("target (exactly one)")
    grp.add_argument("--depth", type=float, help="layer depth h/d")
    grp.add_argument("--holdup", type=float, help="hold-up H")
    p.add_argument("--near-mdot", type=float, help="the steady state nearest this mdot*")
    p.add_argument("--relax", type=float, help="fed chute with relaxation length L~")
    p.add_argument("--nev", type=int, default=6, help="eigenvalues to report (default 6)")
    p.add_argument("--normal-inertia", action="store_true", help="the full normal momentum "
                   "(docs/model.md §5b): adds the normal (compaction) modes")


def _growth_rates(flow, nev: int) -> np.ndarray:
    """flow.growth_rates, a failure of the eigenvalue solver reported as such."""
    from petsc4py import PETSc

    try:
        with Progress().ticking("stability: eigenvalues"):
            return flow.growth_rates(nev=nev)
    except ValueError as err:          # nev beyond what the solver can compute accurately
        raise ParameterError(f"--{err}") from None
    except (PETSc.Error, SystemError, ArithmeticError) as err:
        if _interrupted(err):
            raise KeyboardInterrupt from err
        raise Failed(f"the eigenvalue solver (SLEPc) failed at this state: "
                     f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None


def run(args: argparse.Namespace) -> int:
    """Solve the steady state and print its rightmost eigenvalues."""
    from ..chute.transient import Transient
    from ..discretize.model import ChuteModel
    from ..solvers.stability import verdict

    chute, sol = _steady_state(args, check=((args.nev < 1,
                                             f"nev = {args.nev} must be at least 1"),))
    fed = args.relax is not None
    model = chute.model
    if args.normal_inertia:          # the same steady state, with the normal momentum (5b)
        model = ChuteModel(chute.params, chute.model.disc, normal_inertia=True,
                           closures=chute.closures)
        model.load_state(chute.model)
    flow = Transient(model, fed=fed)
    if fed:
        flow.set_feed(sol.values["mdot"], args.relax)
    if args.normal_inertia:
        flow.settle()
    sigma = _growth_rates(flow, args.nev)
    v = sol.values
    out = dict(growth_rate=float(sigma[0].real), stable=verdict(sigma[0].real,
                                                                flow.growth_accuracy),
               growth_accuracy=flow.growth_accuracy,
               eigenvalues=[{"real": float(s.real), "imag": float(s.imag)} for s in sigma],
               depth=v["depth"], holdup=v["holdup"], mdot=v["mdot"],
               chute="fed" if fed else "closed", relax=args.relax,
               model="5b" if args.normal_inertia else "5a", friction=args.friction,
               closures=chute.closures.metadata())
    _finite(out, ("growth_rate", "depth", "holdup", "mdot"), "stability")
    emit(out, args.json)
    return EXIT_DONE

