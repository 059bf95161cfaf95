# # Figure 11 of Anderson & Jackson (1992): the collisional theory, smooth plane, 15.5 degrees
#
# ## What this demo shows
# The full collisional theory (p_f = 0, as in figure 6) on the smooth plane, now at 15.5 degrees:
# tan^2(15.5 deg) lies between tan^2(theta0) (theta0 = 15.49 deg, eq. 32) and L/M, where Haff's
# high-density theory has no solution at all (section 3).  The full theory still has one: panel
# (a), mdot* against h/d, rises monotonically (no maximum, no return to mdot* = 0 as at 15 deg);
# panels (b)-(d) give nu, u*, T* at the numbered points.
#
# Checked: Haff has no solution at 15.5 deg; mdot* and h/d rise monotonically along the whole
# branch (no fold, no extremum, no asymptote).  The paper also says the nu profiles "appear to be
# converging to a limiting profile which does not lie close to nu0 throughout the depth"; this
# demo prints how the profiles move between the numbered points instead of asserting it (see the
# printout: here the layer above a hot basal shear layer keeps densifying toward nu0 and cooling,
# while nu at the plane levels off near 0.63).
#
# Outputs: fig11.png, fig11_branch.csv, fig11_points.csv, fig11_points.xdmf/.h5.
# On CI the branch stops at h/d = 25, on 100 cells.
#
# ## Implementation

# +
import os
import time
from pathlib import Path

import numpy as np

from granflow_fem.chute.branch import trace_branch
from granflow_fem.io import figures
from granflow_fem.physics.analytic import haff
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
DISC = Discretization(cells=100) if CI else Discretization()   # CI: 100 P2 cells
THETA, UPPER = 15.5, (25.0 if CI else 40.0)
MARKS = [2.0, 5.0, 10.0, 15.0, 20.0] + ([] if CI else [30.0, 40.0])

# -

# ## The branch

# +
params = make_parameters("smooth", "collisional", theta=THETA)
t0 = time.perf_counter()
chute = SteadyStates(params, DISC)
branch = trace_branch(chute, 1.0, UPPER, marks=MARKS, ds_max=0.5)
elapsed = time.perf_counter() - t0
h = haff(params)

print(f"Figure 11: collisional theory, smooth plane, {THETA} deg, h/d 1..{UPPER:g} "
      f"({len(branch)} points, {elapsed:.1f} s)")
print(f"  Haff (section 3): case {h['case']} (theta0 = {h['theta0_deg']:.3f} deg: no solution)")
print(f"  branch end: {branch.end}; events: {[e['kind'] for e in branch.events] or 'none'}; "
      f"mdot* monotone: {bool(np.all(np.diff(branch.mdot) > 0))}, mdot* = "
      f"{branch.mdot[-1]:.2f} at h/d = {branch.depth[-1]:.2f}")
print("  nu at y/h = 0, 0.25, 0.5, 0.75, 1 and T* at the plane and the surface:")
prev = None
for mk in branch.marks:
    p = mk.profiles
    at = np.interp([0.0, 0.25, 0.5, 0.75, 1.0], p["y_over_h"], p["nu"])
    move = "" if prev is None else f"  largest change from point {mk.number - 1}: " \
        f"{np.max(np.abs(at - prev)):.4f}"
    print(f"    point {mk.number}: h/d = {mk.values['depth']:5.1f}  "
          f"mdot* = {mk.values['mdot']:7.3f}"
          f"  nu {' '.join(f'{x:.4f}' for x in at)}  T* {p['T'][0]:.3g} / {p['T'][-1]:.3g}{move}")
    prev = at
last = branch.marks[-1].profiles
print(f"  at the last point 1 - nu/nu0 is {1 - last['nu'][0] / params.nu0:.3f} at the plane and "
      f"{1 - np.interp(0.5, last['y_over_h'], last['nu']) / params.nu0:.1e} at mid-depth: the "
      "profiles approach nu0 above a basal shear layer (paper: a limiting profile not close to "
      "nu0 throughout the depth - a figure reading, not checked)")

# -

# ## Outputs

# +
OUT.mkdir(parents=True, exist_ok=True)
fig = figures.branch_figure(branch, f"Collisional theory, smooth plane, {THETA:g}$^\\circ$ "
                            "(Anderson & Jackson 1992, figure 11)")
png = figures.save(fig, OUT / "fig11.png")
figures.write_branch_csv(OUT / "fig11_branch.csv", branch)
figures.write_marks(OUT / "fig11_points", branch)
print(f"wrote {png}, fig11_branch.csv, fig11_points.csv, fig11_points.xdmf in {OUT}")

# -

# ## Checks

# +
assert h["case"] is None and h["depth"] is None, "Haff should have no solution at 15.5 deg"
assert branch.end == "left the range" and not branch.events, branch.events
assert np.all(np.diff(branch.mdot) > 0) and np.all(np.diff(branch.depth) > 0), "not monotone"
# -
