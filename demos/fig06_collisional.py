# # Figure 6 of Anderson & Jackson (1992): the full collisional theory, smooth plane, 15 degrees
#
# ## What this demo shows
# The collisional theory (Lun et al. closures, no frictional stress: p_f = 0) on the smooth plane
# of Table 1 inclined at 15 degrees.  Fully developed steady states are traced in depth by
# pseudo-arclength continuation from a thin layer (docs/model.md §5a):
#
# $$
# \begin{aligned}
# f_1 T^* &= H (1 - \xi) + W, \qquad 0 = B + \frac{1}{H}\frac{dS}{d\xi}, \qquad
#   S = f_2 \sqrt{T^*}\,\frac{d\tilde u}{d\tilde y}, \\
# 0 &= \frac{1}{H}\frac{d}{d\xi}\left[f_3 \sqrt{T^*}\,\frac{\nu}{H}\frac{dT^*}{d\xi}\right]
#   + \frac{S}{\nu}\frac{d\tilde u}{d\tilde y} - \frac{f_5 T^{*3/2}}{\nu},
# \end{aligned}
# $$
#
# with the wall laws (17)-(18) and the one-layer surface load W.  Panel (a): the mass flow rate
# mdot* = mdot/(rho_p (g d^3)^(1/2)) against h/d rises from the origin, passes a maximum and falls
# to zero on a vertical asymptote: the dense limit nu -> nu0, T* -> 0, where the high-density
# (Haff) theory of section 3 puts every solution at one depth (eq. 30: h/d = 17.10 at 15 deg).
# Panels (b)-(d): profiles of nu, u* = u/(g h sin theta)^(1/2) and T* = T/(g d cos theta) against
# y/h at the numbered points of (a): thicker layers are denser, slower and colder (section 4).
#
# Checked (paper section 4; the maximum is our own measurement, the paper gives no number):
# - mdot* has one maximum, 9.854 at h/d = 11.40 (200 P2 cells);
# - mdot* -> 0 at a finite depth, 16.30, below Haff's dense limit 17.10 (the surface load W of
#   this model puts the asymptote a little below it; the paper reads "just less than 18");
# - at the last point the layer is dense and cold throughout: nu -> nu0 = 0.65, T* -> 0.
#
# Outputs (in $GRANFLOW_OUT, default out/): fig06.png, fig06_branch.csv, fig06_points.csv,
# fig06_points.xdmf/.h5 (the profiles at the numbered points, Time = point number).
# On CI (environment variable CI set) 100 cells instead of 200.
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
THETA = 15.0
MARKS = [1.5, 4.0, 8.0, "max", 14.0, 16.0, "end"]     # the numbered points of panel (a)

# -

# ## The branch from a thin layer to the dense-limit asymptote

# +
params = make_parameters("smooth", "collisional", theta=THETA)
t0 = time.perf_counter()
chute = SteadyStates(params, DISC)
branch = trace_branch(chute, 1.0, 30.0, marks=MARKS, ds_max=0.3,
                              stability=True)
elapsed = time.perf_counter() - t0
haff_depth = haff(params)["depth"]

d, m = branch.depth, branch.mdot
(peak,) = branch.events_of("max")
last = {k: v[-1] for k, v in branch.values.items()}
zero = branch.end_depth                         # where mdot* reaches 0 (on the asymptote)
print(f"Figure 6: collisional theory, smooth plane, {THETA} deg "
      f"({len(branch)} points, {chute.model.disc.cells} P{chute.model.disc.degree} cells, "
      f"{elapsed:.1f} s)")
print(f"  branch end: {branch.end}")
print(f"  maximum mdot* = {peak['mdot']:.4f} at h/d = {peak['depth']:.3f}")
print(f"  mdot* -> 0 at h/d = {zero:.4f}")
print(f"  last point: h/d = {last['depth']:.4f}, mdot* = {last['mdot']:.4g}, "
      f"mean nu = {last['nu_mean']:.5f}, T0* = {last['T_base']:.3g}")
print(f"  Haff's dense limit (eq. 30): h/d = {haff_depth:.3f}; paper: zero flow 'just less than "
      f"18' (figure reading)")
rise = d[m >= 0.5 * peak["mdot"]][0] - d[0]            # from h/d = 1 up to half the maximum
fall = zero - d[(d > peak["depth"]) & (m < 0.5 * peak["mdot"])][0]   # half the maximum to 0
print(f"  mdot* falls from max/2 to 0 within {fall:.3f} in h/d (it rose from h/d = 1 to max/2 "
      f"over {rise:.3f}): a near-vertical asymptote")
for mk in branch.marks:
    p = mk.profiles
    print(f"  point {mk.number}: h/d = {mk.values['depth']:7.3f}  mdot* = {mk.values['mdot']:7.4f}"
          f"  nu(plane, surface) = {p['nu'][0]:.4f}, {p['nu'][-1]:.4f}"
          f"  u*(surface) = {p['u_star'][-1]:.4f}  T*(plane) = {p['T'][0]:.4g}")

# -

# ## Linear stability with the hold-up fixed (closed chute): rightmost eigenvalue per point

# +
branch.report_stability()        # checks: it changes exactly where the hold-up turns

# -

# ## Outputs

# +
OUT.mkdir(parents=True, exist_ok=True)
fig = figures.branch_figure(branch, f"Collisional theory, smooth plane, {THETA:g}$^\\circ$ "
                            "(Anderson & Jackson 1992, figure 6)")
ax = fig.axes[0]
ax.axvline(haff_depth, color="gray", ls=":", label=f"Haff dense limit, $h/d$ = {haff_depth:.2f}")
ax.set_xlim(0.0, haff_depth + 1.0)
ax.legend(fontsize=8, loc="upper left")
png = figures.save(fig, OUT / "fig06.png")
figures.write_branch_csv(OUT / "fig06_branch.csv", branch,
                         extra={"growth_rate": branch.values["growth_rate"],
                                "stable": branch.verdicts})
figures.write_marks(OUT / "fig06_points", branch)
print(f"wrote {png}, fig06_branch.csv, fig06_points.csv, fig06_points.xdmf in {OUT}")

# -

# ## Checks against the paper (section 4) and our measurement

# +
assert len(branch.events_of("max")) == 1 and not branch.events_of("fold"), branch.events
assert abs(peak["mdot"] - 9.854) < 0.01 and abs(peak["depth"] - 11.40) < 0.05
assert m[-1] < 0.02 * peak["mdot"], "mdot* does not fall to zero"
assert 16.0 < zero < haff_depth, "the zero-flow depth is not just below Haff's dense limit"
assert fall < 0.15 * rise, "the fall to zero flow is not steep"
end = branch.marks[-1].profiles
assert end["nu"].min() > 0.99 * params.nu0 and end["T"].max() < 1e-3, "last layer not dense, cold"
surface_u = [mk.profiles["u_star"][-1] for mk in branch.marks]
assert np.all(np.diff(surface_u[2:]) < 0), "u* does not fall with depth beyond the rise"
# -
