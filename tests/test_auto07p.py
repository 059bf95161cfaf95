"""The AUTO-07p peer (benchmarks/auto07p, issue 12) against granflow at Table 3.

Skipped, with the reason, where gfortran or the Debian package auto-07p is missing (CI).  The
peer is an independent discretization (orthogonal collocation in the depth coordinate, exact
Coulomb locking) of the same steady equations; granflow's default inverse friction law is
within 1.3e-7 of the exact model at Table 3 (benchmarks/FRICTION.md) and AUTO's NTST = 50
mesh within 1e-6 (its collocation error at the corner of the velocity profile where the layer
locks; benchmarks/REPORT.md, AUTO's NTST sweep), so the two must agree to 2e-6.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.auto07p import run as auto07p  # noqa: E402

pytestmark = pytest.mark.skipif(auto07p.missing() is not None,
                                reason=f"AUTO-07p peer: {auto07p.missing()}")

TOLERANCE = 2e-6
KEYS = ("mdot", "u_surface", "u_slip", "T_base", "holdup", "nu_surface")


@pytest.fixture(scope="module")
def auto_fig7a(tmp_path_factory):
    from granflow_fem.core.parameters import make_parameters

    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    return auto07p.fig7a(params, auto07p.Settings(ntst=50), tmp_path_factory.mktemp("auto07p"))


@pytest.mark.parametrize("key", KEYS)
def test_table3_agrees_with_granflow(auto_fig7a, table3, key):
    assert table3.params.friction == "inverse"
    assert auto_fig7a["table3"][key] == pytest.approx(table3.values[key], rel=TOLERANCE)

