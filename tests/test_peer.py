"""The finite-element solver against the independent collocation peer (benchmarks/peer_bvp.py).

The peer solves the paper's own steady form (docs/model.md §7, A1-A6 in Y = y/h) with
scipy's solve_bvp from its own thin-layer start, sharing only the closure functions with the
package.  Both discretize the same continuous problem (the same regularized Coulomb law), so
at a tight peer tolerance their difference is the FE discretization error: measured 1.6e-7 in
mdot* at Table 3 for the default 200 P2 cells (the peer at tol 1e-5 agrees with a 1600-cell
FE reference to 2e-8).  The assertions leave a margin of about 50x over those measurements.
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.peer_bvp import PeerBVP  # noqa: E402
from granflow_fem.core.parameters import make_parameters  # noqa: E402

TABLE3_DEPTH = 9.89
KEYS = ("holdup", "mdot", "T_base", "u_slip", "u_surface", "nu_mean", "nu_surface")


@pytest.fixture(scope="module")
def peer_fc():
    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    peer = PeerBVP(params, tol=1e-5)
    return peer, peer.branch(TABLE3_DEPTH * 1.05)


def _relative(fe: dict, peer: dict) -> dict:
    return {k: abs(peer[k] / fe[k] - 1.0) for k in KEYS}


def test_table3_point_agrees(table3, peer_fc) -> None:
    peer, branch = peer_fc
    state = peer.on_branch_at_depth(branch, TABLE3_DEPTH)
    diff = _relative(table3.values, state.values)
    assert diff["mdot"] < 1e-5, diff
    assert max(diff.values()) < 1e-4, diff


def test_thin_layer_start_agrees(peer_fc) -> None:
    """The first point of both branches (h/d = 1), each from its own cold start."""
    from granflow_fem.chute.steady import SteadyStates

    peer, branch = peer_fc
    chute = SteadyStates(make_parameters("smooth", "frictional-collisional", theta=15.0))
    fe = chute.solve("depth", 1.0).values
    diff = _relative(fe, branch[0].values)
    assert max(diff.values()) < 1e-5, diff


def test_collisional_point_agrees(steady) -> None:
    """Fig 6a (collisional theory, 15 deg) at h/d = 10, near the maximum of mdot*."""
    fe = steady("collisional", "depth", 10.0)
    peer = PeerBVP(make_parameters("smooth", "collisional", theta=15.0), tol=1e-5)
    state = peer.on_branch_at_depth(peer.branch(10.5), 10.0)
    diff = _relative(fe.values, state.values)
    assert diff["mdot"] < 1e-5, diff
    assert max(diff.values()) < 1e-4, diff


def test_peer_finds_the_s_shape(peer_fc) -> None:
    """The peer's own branch (continued in u_sl*) turns back in h/d twice, like Fig 7a."""
    _, branch = peer_fc
    depth = [s.A for s in branch]
    slips = [s.values["u_slip"] for s in branch]
    assert all(b < a for a, b in zip(slips, slips[1:]))
    turns = [i for i in range(1, len(depth) - 1)
             if (depth[i] - depth[i - 1]) * (depth[i + 1] - depth[i]) < 0]
    assert len(turns) == 2
