"""The vocabulary of the regime atlas (:mod:`granflow_fem.chute.atlas`): the kinds of curves it
traces and the parameters it varies.  Plain constants, importable without the solver stack: the
command line lists them in its options before it starts PETSc.

The kinds are the codimension-one points of the steady branch in h/d (docs/model.md §5c), each
the zero set of the derivative along the branch of one quantity (QUANTITY):

    depth_fold        dA/ds = 0     A = h/d
    mdot_extremum     dmdot*/ds = 0
    holdup_extremum   dH/ds = 0
"""

from __future__ import annotations

from ..core.parameters import CONTINUATION

KINDS = ("depth_fold", "mdot_extremum", "holdup_extremum")
QUANTITY = {"depth_fold": "depth", "mdot_extremum": "mdot", "holdup_extremum": "holdup"}
# the second parameter of the curves: every continuable physical parameter (its branch label;
# angles in degrees)
OVER = tuple(label for label, c in CONTINUATION.items() if c.field is not None)
# the third parameter of a sweep, one atlas per value: its label or field -> Parameters field
SWEEPABLE = {key: c.field for c in CONTINUATION.values() if c.field is not None
             for key in (c.label, c.field)}
