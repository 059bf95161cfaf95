"""``granflow closures``: the closure menu, family by family: name, formula, source (and how a
closure enters the chute where that differs from its CFD code); ``--json`` for tools.  A run
selects closures with ``--closures FAMILY=NAME[,FAMILY=NAME...]`` (docs/closures.md)."""

from __future__ import annotations

import argparse
import textwrap

from ..io.console import emit
from .options import EXIT_DONE

WIDTH = 100


def add_arguments(sub: argparse._SubParsersAction) -> None:
    """The closures subcommand's parser."""
    p = sub.add_parser("closures", help="the closure menu (--closures FAMILY=NAME)",
                       description="The kinetic-theory closures that --closures FAMILY=NAME "
                       "selects on steady, branch, transient, stability and atlas: OpenFOAM's "
                       "(under its names, computing what OpenFOAM computes, in the chute's "
                       "scaling), the paper's (AndersonJackson, the default) and others.")
    p.add_argument("--family", choices=["radial", "pressure", "viscosity", "conductivity",
                                        "frictional", "wall"], help="list one family only")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=command, jit=False)


def command(args: argparse.Namespace) -> int:
    """Print the menu."""
    from ..physics.menu import entries

    rows = [c.row() for c in entries() if args.family in (None, c.family)]
    if args.json:
        emit({"closures": rows}, True)
        return EXIT_DONE
    family = None
    for row in rows:
        if row["family"] != family:
            family = row["family"]
            print(f"{family}:")
        mark = " (default, the paper's)" if row["default"] else ""
        print(f"  {row['name']}{mark}")
        for label in ("formula", "source", "chute"):
            if row[label]:
                print(textwrap.fill(row[label], WIDTH, initial_indent=f"    {label}: ",
                                    subsequent_indent=" " * 6))
    return EXIT_DONE
