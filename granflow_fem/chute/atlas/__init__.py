"""Regime atlas: the fold and extremum curves of the mdot*-h/d branch in two parameters.

Along the steady branch at one inclination (the mdot*-h/d curve of Fig 7a, parameter A = h/d)
three kinds of codimension-one points matter (docs/model.md §5c):

    depth_fold        dA/ds = 0     folds in h/d: three steady states at one depth between a pair
    mdot_extremum     dmdot*/ds = 0 a fed chute (flow-rate control) changes stability there
    holdup_extremum   dH/ds = 0     a closed chute (H fixed) changes stability there

Each is the zero set of g = grad(phi) . t (phi = A, mdot*, H; t the kernel direction of the
Jacobian) on the branch, so with a second parameter mu (theta or any other of OVER) promoted
to an unknown, [R = 0; g = 0] is a curve in (state, A, mu), continued by pseudo-arclength
(:class:`granflow_fem.solvers.extended.ExtendedSystem`).  Where a curve turns back in mu two
points of its kind merge: a cusp, where the S-shape (or the pair of extrema) is born.  A curve
ends where mu leaves the range, the state leaves reach, the layer locks or stops, it closes on
itself or the continuation stalls; the end says which (:mod:`.tracing`).

Discovery: one-parameter branches from a thin layer at ``seeds`` values of mu across the range
give the folds and extrema there (seeds); each seed not already on a traced curve of its kind is
continued both ways.  A piece of the solution set that has split off the thin-layer branch is
reached by continuing its curves from a mu where it was still connected.

Two meshes (``Atlas(trace_cells=...)``): the curves may be traced, seeded and checked on a
coarse copy of the mesh, every cusp, section and curve end then solved again on the fine one,
whose numbers are the ones reported (the curves' points stay the coarse mesh's).

Modules: :mod:`.systems` (the branch and extended systems on one mesh, moves between meshes;
:class:`Curve`), :mod:`.tracing` (one curve, its corners and refits), :mod:`.cusps` (location
from pairs, verification on branches, mesh check), :mod:`.atlas` (:class:`Atlas`: seeds,
curves, result).  The kinds and the parameters are in :mod:`granflow_fem.chute.regimes`.
"""

from ..regimes import KINDS, OVER
from .map import Atlas
from .systems import Curve

__all__ = ["KINDS", "OVER", "Atlas", "Curve"]
