# # Figure 12 of Anderson & Jackson (1992): the locked-flow temperature profile at h/d = 9.89
#
# ## What this demo shows
# The frictional-collisional theory on the smooth plane at 15 degrees, h/d = 9.89 (the point of
# Table 3): a dense block sliding on a thin shear layer.  In the block du/dY = 0 and nu is nearly
# uniform, so the energy balance (A3) reduces to (A10), f3 d/dY[T*^(1/2) dT*/dY] = A^2 f5 T*^(3/2),
# whose solution with zero flux at the free surface is (A11),
#
# $$
# T^{*3/2} = T_0^{*3/2}\, e^{-\lambda Y}\,
#   \frac{1 + e^{-2\lambda (1 - Y)}}{1 + e^{-2\lambda}}, \qquad
# \lambda = A \left(\frac{3 f_5}{2 f_3}\right)^{1/2} \quad \text{(A12)},
# $$
#
# and, dropping the braces (they matter only near the surface), the exponential (A13),
# $T^* = T_0^* e^{-2\lambda Y/3}$.  T0* and nu come from the explicit solution (A14)-(A22)
# (analytic.locked_flow).  The figure compares both with the finite-element T*(y/h).
#
# Checked (Appendix: "(A11) and (A13) give a good representation of the actual particle
# temperature profile"): |T*_FE - T*_(A11)| < 2 % of T0* over the whole layer; (A13) as good in
# the lower two thirds and worse near the surface, where the braces of (A11) matter; the decay
# rate of the FE profile in the block within 5 % of 2 lambda/3; T0* within 2 % of Table 3.
#
# Outputs: fig12.png, fig12.csv (y/h, T* FE, (A11), (A13)), fig12_profile.xdmf/.h5.
# On CI 100 cells instead of 200.
#
# ## Implementation

# +
import math
import os
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.io import figures
from granflow_fem.physics.analytic import locked_flow, locked_temperature
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.discretize.model import Discretization
from granflow_fem.io.xdmf import ProfileSeries
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
CI = bool(os.environ.get("CI"))
DISC = Discretization(cells=100) if CI else Discretization()   # CI: 100 P2 cells
DEPTH = 9.89
PAPER_T0 = 0.1192                                   # Table 3, numerical solution

# -

# ## The FE steady state and the explicit locked flow

# +
params = make_parameters("smooth", "frictional-collisional", theta=15.0)
t0 = time.perf_counter()
chute = SteadyStates(params, DISC)
values = chute.solve("depth", DEPTH).values
prof = chute.model.profiles()
elapsed = time.perf_counter() - t0
explicit = locked_flow(params, DEPTH)
Y, T = prof["y_over_h"], prof["T"]
a11, a13 = locked_temperature(explicit, Y)

lower = Y <= 2.0 / 3.0
err11, err13 = np.abs(T - a11) / T[0], np.abs(T - a13) / T[0]
block = (Y > explicit["Y_L"] + 0.03) & (Y < 2.0 / 3.0)         # above the shear layer
slope = -np.polyfit(Y[block], np.log(T[block]), 1)[0]
rate = 2.0 * explicit["lambda"] / 3.0
print(f"Figure 12: T* at h/d = {DEPTH}, smooth plane, 15 deg (FE solve {elapsed:.1f} s)")
print(f"  T0*: FE {T[0]:.4f}, explicit (A15) {explicit['T_base']:.4f}, paper (Table 3) "
      f"{PAPER_T0}; lambda (A12) = {explicit['lambda']:.4f}, nu (A22) = {explicit['nu_mean']:.4f}")
print(f"  max |T*_FE - (A11)| / T0*: {err11.max():.4f} (whole layer), {err11[lower].max():.4f} "
      f"(y/h < 2/3)")
print(f"  max |T*_FE - (A13)| / T0*: {err13.max():.4f} (whole layer), {err13[lower].max():.4f} "
      f"(y/h < 2/3)")
print(f"  at the free surface T*: FE {T[-1]:.5f}, (A11) {a11[-1]:.5f}, (A13) {a13[-1]:.5f}")
print(f"  decay rate -d ln T*/d(y/h) of the FE profile in {Y[block][0]:.3f} < y/h < 2/3: "
      f"{slope:.3f}; (A13): 2 lambda/3 = {rate:.3f} ({100 * (slope / rate - 1):+.1f} %)")

# -

# ## Outputs

# +
OUT.mkdir(parents=True, exist_ok=True)
fig = Figure(figsize=(10, 4.6), layout="constrained")
lin, log = fig.subplots(1, 2, sharey=True)
for ax in (lin, log):
    ax.plot(T, Y, "k-", lw=2.0, label="finite elements (full equations)")
    ax.plot(a11, Y, "C0--", label="explicit (A11)")
    ax.plot(a13, Y, "C3:", lw=2.0, label="explicit (A13)")
    ax.axhline(explicit["Y_L"], color="0.6", lw=0.8)
    ax.set_xlabel(figures.LABELS["T"])
    ax.grid(True, alpha=0.3)
lin.annotate(f"$Y_L$ = {explicit['Y_L']:.3f} (A18)", (0.005, explicit["Y_L"]),
             textcoords="offset points", xytext=(0, 3), fontsize=8, color="0.4")
lin.set_ylabel(figures.LABELS["y_over_h"])
lin.set_ylim(0.0, 1.0)
lin.set_xlim(left=0.0)
lin.legend(fontsize=8)
lin.set_title("(a)", loc="left", fontsize=10)
log.set_xscale("log")
log.set_title("(b) logarithmic $T^*$: (A13) is a straight line", loc="left", fontsize=10)
fig.suptitle(f"Particle temperature, frictional-collisional theory, smooth plane, 15$^\\circ$, "
             f"$h/d$ = {DEPTH} (Anderson & Jackson 1992, figure 12)")
png = figures.save(fig, OUT / "fig12.png")
with open(OUT / "fig12.csv", "w") as f:
    f.write("y_over_h,T_fem,T_A11,T_A13\n")
    f.writelines(f"{y:.10g},{t:.10g},{p:.10g},{q:.10g}\n" for y, t, p, q in zip(Y, T, a11, a13))
with ProfileSeries(OUT / "fig12_profile.xdmf") as series:
    series.write(DEPTH, {**prof, "T_A11": a11, "T_A13": a13, "mdot": values["mdot"]})
print(f"wrote {png}, fig12.csv and fig12_profile.xdmf in {OUT}")

# -

# ## Checks

# +
assert abs(T[0] / PAPER_T0 - 1) < 0.02, "T0* differs from Table 3 by more than 2 %"
assert err11.max() < 0.02 and err13[lower].max() < 0.02, "(A11)/(A13) do not represent T*"
assert abs(a11[-1] / T[-1] - 1) < abs(a13[-1] / T[-1] - 1), "(A11) not better at the surface"
assert abs(slope / rate - 1) < 0.05 and math.isfinite(slope)
# -
