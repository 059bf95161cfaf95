"""The closure menu: the kinetic-theory closures of CFD codes and of the literature as closure
sets of the chute, selectable by name (``--closures FAMILY=NAME[,FAMILY=NAME...]``).

Families (one module each): radial (g0), pressure (f1), viscosity (f2 and the bulk viscosity),
conductivity (f3), frictional (N_f*), wall (the wall laws (17)-(18)).  Each model is a
:class:`MenuClosure` named as OpenFOAM v1912 names it where OpenFOAM has it (then it computes
what OpenFOAM computes, in the chute's scaling; benchmarks/openfoam/FORMULAS.md), or as its
authors or the paper do ("AndersonJackson" is the paper's in every family, the default).
:func:`select` makes the closure set of a selection on top of the paper's: the closures it
names replace the paper's, the paper's built on them (f6 ... f8, the wall laws on g0) use them.
:mod:`.openfoam` evaluates a selection in OpenFOAM's dimensional form.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping

from ...core.errors import ParameterError
from ...core.parameters import Parameters
from ..closures import LUN_JOHNSON_JACKSON, ClosureSet
from . import conductivity, frictional, pressure, radial, viscosity, wall
from .base import (ALPHA_DELTA_MIN, BOUND, BOUND_FROM, HRENYA_SINCLAIR_L_OVER_D, MenuClosure)

MENU: dict[str, dict[str, MenuClosure]] = {
    module.__name__.rsplit(".", 1)[1]: {c.name: c for c in module.ENTRIES}
    for module in (radial, pressure, viscosity, conductivity, frictional, wall)}
MENU_FAMILIES: tuple[str, ...] = tuple(MENU)

__all__ = ["MENU", "MENU_FAMILIES", "BOUND", "MenuClosure", "entries", "parse", "select",
           "bind", "constants_of", "continued_constants"]


def entries() -> list[MenuClosure]:
    """Every closure of the menu, family by family."""
    return [c for family in MENU.values() for c in family.values()]


def parse(text: str) -> list[MenuClosure]:
    """The closures of a selection "FAMILY=NAME[,FAMILY=NAME...]", in the menu's order.

    ParameterError (exit 2) for an unknown family (listing the families), an unknown name
    (listing that family's names), a closure the chute refuses, and a family given twice
    with closures that replace the same ones."""
    chosen: list[MenuClosure] = []
    for item in (part.strip() for part in text.split(",")):
        family, sep, name = (s.strip() for s in item.partition("="))
        if not sep or not family or not name:
            raise ParameterError(f"--closures {text!r}: {item!r} is not FAMILY=NAME (families: "
                                 f"{', '.join(MENU_FAMILIES)})")
        if family not in MENU:
            raise ParameterError(f"--closures: unknown closure family {family!r}; families: "
                                 f"{', '.join(MENU_FAMILIES)}")
        if name not in MENU[family]:
            near = difflib.get_close_matches(name, MENU[family], n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]}?)" if near else ""
            raise ParameterError(f"--closures: unknown {family} closure {name!r}{hint}; {family} "
                                 f"closures: {', '.join(MENU[family])}")
        closure = MENU[family][name]
        if closure.refused:
            raise ParameterError(f"--closures: {family}={name} is {closure.refused}")
        clash = [c for c in chosen if set(c.methods) & set(closure.methods)]
        if clash:
            raise ParameterError(f"--closures: {family}={name} and {clash[0].family}="
                                 f"{clash[0].name} replace the same closures "
                                 f"({', '.join(sorted(set(clash[0].methods) & set(closure.methods)))})")
        chosen.append(closure)
    order = [c for family in MENU.values() for c in family.values()]
    return sorted(chosen, key=order.index)


def constants_of(params: Parameters) -> dict[str, float]:
    """The constants of :data:`BOUND` from the run's parameters (cgs inside Parameters)."""
    return {"e": params.e, "nu_min": params.nu_min, "rho_si": params.rho_p * 1e3,
            "pressure_scale_pa": params.rho_p * params.g * params.d / 10.0,
            "L_over_d": HRENYA_SINCLAIR_L_OVER_D, "alpha_delta_min": ALPHA_DELTA_MIN}


def bind(chosen: list[MenuClosure], constants: Mapping[str, float],
         base: ClosureSet = LUN_JOHNSON_JACKSON) -> ClosureSet:
    """``base`` with the chosen closures in place of its own, named by the selection
    ("radial=CarnahanStarling,viscosity=Gidaspow"), holding the constants they read."""
    name = ",".join(f"{c.family}={c.name}" for c in chosen)
    methods = {k: fn for c in chosen for k, fn in c.methods.items()}
    needed = sorted({k for c in chosen for k in c.binds})
    selection: dict[str, list[str]] = {}
    for c in chosen:
        selection.setdefault(c.family, []).append(c.name)
    return base.replace(name, constants={k: float(constants[k]) for k in needed},
                        selection=selection, **methods)


def select(text: str, params: Parameters, base: ClosureSet = LUN_JOHNSON_JACKSON) -> ClosureSet:
    """The closure set of the selection ``text`` for a run with ``params`` (:func:`parse`,
    :func:`bind`)."""
    return bind(parse(text), constants_of(params), base)


def continued_constants(closures: ClosureSet, fields: set[str]) -> list[str]:
    """The constants the set holds that come from one of the Parameters ``fields`` (a run that
    varies those would keep the constant at its start: such a run is refused)."""
    return [k for k in closures.constants if set(BOUND_FROM[k]) & fields]
