# # Figure 10 of Anderson & Jackson (1992): the rough plane at 19.5 degrees
#
# This demo shows
# - the steady branch of the frictional-collisional theory on the rough plane of Table 1,
#   traced by arclength continuation from a thin layer to h/d = 30: the mass flow rate rises
#   monotonically with the depth, with no fold (section 4 of the paper);
# - the profiles at the numbered points: a loose, fast, hot flow that shears through its whole
#   depth, hottest at the free surface, against the dense locked flow of the smooth plane;
# - the linear stability of every point with the hold-up fixed: two short arcs are unstable,
#   3.63 < h/d < 3.84 (see the inset) and 4.65 < h/d < 10.8, exactly between turns of the
#   hold-up H along the branch ([model.md §6](../docs/model.md#6-stability-of-steady-states)).
#
# Outputs in `$GRANFLOW_OUT` (default `out/`): `fig10.png`, `fig10_branch.csv`,
# `fig10_points.csv`, `fig10_points.xdmf/.h5`.  With `CI` set the branch stops at h/d = 21, on
# 100 cells.
#
# ## The rough plane
#
# The rough plane has diffuse, inelastic wall collisions ($e_w = 0.80$, specularity
# $\phi' = 0.85$) and a high wall friction angle ($\phi = 12.3^\circ$, $\delta_w = 28.5^\circ$).
# The wall law (18) makes the plane a sink of pseudo-thermal energy when the slip is small: the
# flux into the material is
#
# $$
# Q = \frac{\pi\sqrt{3}}{6\nu_0}\,\nu g_0 \sqrt{T}
#     \left(\phi' u_{sl}^2 - \tfrac{3}{2}(1 - e_w^2)\,T\right),
# $$
#
# negative for small $u_{sl}$.  The layer is then heated by its own shear and cooled at the
# plane, and $T^*$ rises toward the free surface.  The paper gives no numbers for this figure;
# the checks are its statements: $\dot m^*$ monotone in $h/d$, and, compared with the smooth
# plane at $h/d = 10$, a looser (lower $\nu$), much faster, hotter flow with little slip.
#
# ## Implementation

# +
import os
import time
from pathlib import Path

import numpy as np

from granflow_fem.chute.branch import trace_branch
from granflow_fem.io import figures
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.discretize.model import Discretization
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
DISC = Discretization(cells=100) if CI else Discretization()   # CI: 100 P2 cells
THETA, UPPER = 19.5, (21.0 if CI else 30.0)
MARKS = [1.5, 3.0, 5.0, 10.0, 20.0] + ([] if CI else [30.0])

# -

# The branch from h/d = 1, with the numbered points solved exactly and each point's growth
# rate (closed chute, `stability=True`); the smooth-plane state at h/d = 10 for comparison.

t0 = time.perf_counter()
params = make_parameters("rough", "frictional-collisional", theta=THETA)
chute = SteadyStates(params, DISC)
branch = trace_branch(chute, 1.0, UPPER, marks=MARKS, ds_max=0.1,
                              stability=True)
smooth_chute = SteadyStates(make_parameters("smooth", "frictional-collisional", theta=15.0),
                     DISC)
smooth = smooth_chute.solve("depth", 10.0).values
smooth_prof = smooth_chute.model.profiles()
elapsed = time.perf_counter() - t0

H = branch.values["holdup"]
print(f"Figure 10: frictional-collisional theory, rough plane, {THETA} deg, h/d 1..{UPPER:g} "
      f"({len(branch)} points, {elapsed:.1f} s with the smooth-plane comparison)")
print(f"  events on the branch: {[e['kind'] for e in branch.events] or 'none'}; "
      f"mdot* monotone in h/d: {bool(np.all(np.diff(branch.mdot) > 0))}")
i_max = int(np.argmax(H))
print(f"  hold-up H: largest {H[i_max]:.3f} at h/d = {branch.depth[i_max]:.2f}, then "
      f"{H[i_max:].min():.3f} (smallest beyond) and {H[-1]:.3f} at h/d = {branch.depth[-1]:.2f}")
rows = []
for mk in branch.marks:
    p, v = mk.profiles, mk.values
    hot = p["T"][-1] / p["T"].max()
    rows.append((v["depth"], p["nu"].mean(), v["u_surface"], v["u_slip"] / v["u_surface"],
                 p["T"][0], p["T"][-1], hot))
    print(f"  point {mk.number}: h/d = {v['depth']:5.1f}  mdot* = {v['mdot']:7.3f}  nu "
          f"{p['nu'].min():.3f}-{p['nu'].max():.3f}  u_L* = {v['u_surface']:.3f}  u_sl*/u_L* = "
          f"{v['u_slip'] / v['u_surface']:.3f}  T*(plane) = {p['T'][0]:.3f}  T*(surface) = "
          f"{p['T'][-1]:.3f} ({hot:.4f} of the largest)")
ten = next(mk for mk in branch.marks if mk.spec == 10.0)
print(f"  smooth plane, 15 deg, h/d = 10: nu {smooth_prof['nu'].min():.3f}-"
      f"{smooth_prof['nu'].max():.3f}  u_L* = {smooth['u_surface']:.3f}  u_sl*/u_L* = "
      f"{smooth['u_slip'] / smooth['u_surface']:.3f}  T*(plane) = {smooth_prof['T'][0]:.3f}  "
      f"T*(surface) = {smooth_prof['T'][-1]:.4f}")

# ## Stability with the hold-up fixed
#
# `report_stability` prints where the rightmost eigenvalue changes sign and checks that it
# changes exactly where the hold-up H turns along the branch.

branch.report_stability()        # checks: it changes exactly where the hold-up turns

# ## Outputs
#
# The short unstable arc near h/d = 3.7 spans 0.2 in h/d: the inset of panel (a) shows it.

OUT.mkdir(parents=True, exist_ok=True)
fig = figures.branch_figure(branch, f"Frictional-collisional theory, rough plane, {THETA:g}"
                            "$^\\circ$ (Anderson & Jackson 1992, figure 10)",
                            zoom=(3.3, 4.2, 0.9, 1.7))
unstable = np.flatnonzero(~branch.stable & ~branch.marginal)
first_arc = unstable[: np.argmax(np.diff(np.r_[unstable, unstable[-1] + 2]) > 1) + 1]
fig.axes[0].child_axes[0].set_title(f"dashed: unstable points, h/d {branch.depth[first_arc[0]]:.2f}"
                                    f" to {branch.depth[first_arc[-1]]:.2f}", fontsize=7)
png = figures.save(fig, OUT / "fig10.png")
figures.write_branch_csv(OUT / "fig10_branch.csv", branch,
                         extra={"growth_rate": branch.values["growth_rate"],
                                "stable": branch.verdicts})
figures.write_marks(OUT / "fig10_points", branch)
print(f"wrote {png}, fig10_branch.csv, fig10_points.csv, fig10_points.xdmf in {OUT}")

# ## Checks (section 4 of the paper)

assert branch.end == "left the range" and not branch.events_of("fold")
assert np.all(np.diff(branch.mdot) > 0) and np.all(np.diff(branch.depth) > 0), "not monotone"
tp = ten.profiles
assert tp["nu"].max() < smooth_prof["nu"].min(), "rough-plane flow not looser"
assert ten.values["u_surface"] > 5 * smooth["u_surface"], "rough-plane flow not much faster"
assert ten.values["u_slip"] / ten.values["u_surface"] < 0.1 < \
    smooth["u_slip"] / smooth["u_surface"], "slip not small on the rough plane"
assert tp["T"].min() > smooth_prof["T"].max(), "rough-plane flow not hotter"
deep = [r for r in rows if r[0] >= 5.0]
assert all(r[5] > 1.5 * r[4] and r[6] > 0.99 for r in deep), "not hottest at the free surface"
