"""``granflow closures``: the closure menu, family by family: name, formula, source, how a
closure enters the chute where that differs from its CFD code and the constants it would hold
for the parameters given (``--plane``, ``--e``, ...); ``--json`` for tools.  A run selects
closures with ``--closures FAMILY=NAME[,FAMILY=NAME...]`` (docs/closures.md)."""

from __future__ import annotations

import argparse
import textwrap

from ..io.console import emit, results
from .options import EXIT_DONE, _params, _subcommand

WIDTH = 100


def add_arguments(sub: argparse._SubParsersAction) -> None:
    """The closures subcommand's parser."""
    p = _subcommand(sub, command, "closures", "the closure menu (--closures FAMILY=NAME)",
                    "The kinetic-theory closures that --closures FAMILY=NAME selects on steady, "
                    "branch, transient, stability and atlas: OpenFOAM's (under its names, "
                    "computing what OpenFOAM computes, in the chute's scaling), the paper's "
                    "(AndersonJackson, the default) and others, with the constants each would "
                    "hold for the parameters given.", theory=False)
    p.add_argument("--family", choices=["radial", "pressure", "viscosity", "conductivity",
                                        "frictional", "wall"], help="list one family only")


def command(args: argparse.Namespace) -> int:
    """Print the menu."""
    from ..physics.menu import constants_of, entries

    held = constants_of(_params(args))
    rows = [dict(c.row(), holds={k: held[k] for k in c.binds})
            for c in entries() if args.family in (None, c.family)]
    if args.json:
        emit({"closures": rows}, True)
        return EXIT_DONE
    family = None
    for row in rows:
        if row["family"] != family:
            family = row["family"]
            print(f"{family}:", file=results())
        mark = " (default, the paper's)" if row["default"] else ""
        print(f"  {row['name']}{mark}", file=results())
        row["holds"] = ", ".join(f"{k} = {v:g}" for k, v in row["holds"].items())
        for label in ("formula", "source", "chute", "holds"):
            if row[label]:
                print(textwrap.fill(row[label], WIDTH, initial_indent=f"    {label}: ",
                                    subsequent_indent=" " * 6), file=results())
    return EXIT_DONE
