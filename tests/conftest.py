"""Shared, expensive steady solves (one per configuration and session).

The Table 3 point of Anderson & Jackson (1992) -- smooth plane, 15 deg, frictional-collisional,
h/d = 9.89 -- is solved once at the default discretization and once at twice the cells; every
test that needs a steady state takes it from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

TABLE3_DEPTH = 9.89


@dataclass
class Steady:
    """One located steady state: the evaluate() values, the nodal profiles and the inputs."""

    params: object
    disc: object
    values: dict
    profiles: dict
    newton_iterations: int
    index: int
    candidates: list


def _solve(theory: str, parameter: str, target: float, cells: int | None = None,
           near_mdot: float | None = None) -> Steady:
    from granflow_fem.chute import Chute
    from granflow_fem.model import Discretization
    from granflow_fem.params import make_parameters

    params = make_parameters("smooth", theory, theta=15.0)
    disc = Discretization() if cells is None else Discretization(cells=cells)
    chute = Chute(params, disc)
    sol = chute.solve(parameter, target, near_mdot=near_mdot)
    values = {k: float(v) for k, v in sol.values.items()}
    profiles = {k: v.copy() for k, v in chute.model.profiles().items()}
    return Steady(params, disc, values, profiles, sol.newton_iterations, sol.index,
                  [dict(c) for c in sol.candidates])


@pytest.fixture(scope="session")
def steady():
    """A cached solver: steady(theory, parameter, target, cells=None, near_mdot=None)."""
    cache: dict = {}

    def get(theory: str, parameter: str, target: float, cells: int | None = None,
            near_mdot: float | None = None) -> Steady:
        key = (theory, parameter, float(target), cells, near_mdot)
        if key not in cache:
            cache[key] = _solve(theory, parameter, target, cells, near_mdot)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def table3(steady) -> Steady:
    """The Table 3 point at the default Discretization()."""
    return steady("frictional-collisional", "depth", TABLE3_DEPTH)


@pytest.fixture(scope="session")
def table3_fine(steady) -> Steady:
    """The Table 3 point at twice the default number of cells."""
    from granflow_fem.model import Discretization

    return steady("frictional-collisional", "depth", TABLE3_DEPTH,
                  cells=2 * Discretization().cells)
