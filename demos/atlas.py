"""Regime atlas of the smooth plane: where in inclination and depth the chute has three states.

What this shows
---------------
Fig 7a of Anderson & Jackson is one inclination (15 deg) of the frictional-collisional theory:
an S-shaped mdot*-h/d branch with two folds in h/d, a maximum and a minimum of mdot* and two
turning points of the hold-up H.  Continuing each of these points in the inclination theta
(``granflow atlas``, the minimally extended system with theta an unknown) draws them as curves
over theta: between the two folds in h/d three steady states share a depth (shaded), between the
hold-up extrema the branch is unstable with H fixed, between the mdot* extrema unstable with the
feed fixed (hatched, docs/model.md §5c).  Cusps (circles) are where a pair of curves meets and
the S is born or dies, each checked on one-parameter branches either side (``verified`` in
atlas.json).  The curves end where they leave the range or the h/d window, or where the
continuation stalls (the reason is in ends.csv): at a singular point of the branch or where a
constitutive threshold at a quadrature point gives the curve corners (those it passes are in
atlas.json, ``corners``).  The 15 deg
line is Fig 7 and the star the Table 3 state (h/d = 9.89).

Outputs (in $GRANFLOW_OUT/atlas, default out/atlas): regime_map.png, curves.csv, cusps.csv,
ends.csv, atlas.json.  The mesh is coarse (40 cells, 4 seed branches) so that the demo runs in a
few minutes; ``granflow atlas`` uses 200 cells and 8 seeds by default.
"""

import os
import sys
from pathlib import Path

from granflow_fem.app.main import main

OUT = Path(os.environ.get("GRANFLOW_OUT", "out")) / "atlas"

if __name__ == "__main__":
    sys.exit(main(["atlas", "--plane", "smooth", "--theory", "frictional-collisional",
                   "--over", "theta", "--from", "12", "--to", "17.5", "--cells", "40",
                   "--seeds", "4", "--out", str(OUT)]))
