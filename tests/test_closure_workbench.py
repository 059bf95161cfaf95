"""Closure sets of the closure workbench (demos/closure_workbench.py) other than the paper's:
the FE solver against the independent collocation peer (benchmarks/peer_bvp.py) on the same
closure objects (benchmarks/closure_peer.py, where ``make bench`` checks every set at four
states).  Both solve the exact model (the FE's inverse Coulomb law at eps = 1e-6 is within 1e-9
of exact locking, the peer locks exactly), the FE on the mesh that meets 1e-7 (doubled until
mdot* changes by less), so their difference is the FE's discretization error and the peer's
collocation error: measured 2.1e-9 in mdot* for lun-savage at h/d 3 (400 P2 cells) and 4.3e-9
for torquato at h/d 2 (200 cells), the hold-ups within 1.7e-9; the check's tolerance is 1e-6."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.closure_peer import SETS, TOL, compare  # noqa: E402
from granflow_fem.core.parameters import make_parameters  # noqa: E402


@pytest.mark.parametrize("key, depth", [("lun-savage", 3.0), ("torquato", 2.0)])
def test_fe_agrees_with_the_peer(key: str, depth: float) -> None:
    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    ws = next(s for s in SETS if s.key == key)
    assert ws.selection                            # not the paper's set
    (row,) = compare(ws, params, [(f"h/d {depth:g}", depth)])
    assert "reason" not in row, row
    assert row["mdot_diff"] < TOL, row
    assert row["holdup_diff"] < TOL, row
