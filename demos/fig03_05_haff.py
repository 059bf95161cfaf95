# # Figures 3 and 5 of Anderson & Jackson (1992): Haff's depth against the inclination
#
# ## What this demo shows
# Haff's high-density collisional theory (section 3) has the fluctuation speed $v$ obey the
# Bessel equation (24),
#
# $$
# v'' + \frac{v'}{z} - \frac{L - M \tan^2\theta}{d^2}\, v = 0,
# $$
#
# with $L$, $M$ from (25) and the constants (12).  Zero stress and zero energy flux at the free
# surface and the thermal wall condition (27) fix the depth h of the layer from the inclination
# alone (not from the flow rate):
#
# - Case 1 (L - M tan^2 theta = W^2 > 0, the "smooth plane"): v = A I0(W z/d) and (30),
#   I1/I0 (W h/d) = (m tan^2 theta - l)/W, which has a root only for l/m < tan^2 theta <
#   tan^2 theta0 (31), theta0 from (32).  h grows with theta and tends to infinity as
#   theta -> theta0 (figure 3).
# - Case 2 (L - M tan^2 theta = -Omega^2 < 0, the "rough plane"): v = A J0(Omega z/d), with a
#   root for L/M < tan^2 theta < l/m (35).  h falls as theta grows and tends to infinity as
#   tan^2 theta -> L/M from above (figure 5).
#
# Parameters of Table 1 (smooth and rough plane).  The figures in the paper are sketches without
# numbers; the numbers checked are those of docs/model.md §9: theta0 = 15.49 deg on the smooth
# plane (so 15 deg is Case 1, h/d = 17.10, and 15.5 deg has no solution) and Case 2 between 18.39
# and 19.98 deg on the rough plane (19.5 deg inside).
#
# Outputs: fig03_05.png, fig03_05.csv (theta, h/d smooth, h/d rough; empty where no solution).
#
# ## Implementation

# +
import math
import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from granflow_fem.io import figures
from granflow_fem.physics.analytic import haff, haff_depth_curve
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
N = 200


def toward(a: float, b: float, n: int = N) -> np.ndarray:
    """n angles from a to b (exclusive), clustered at b where the depth diverges."""
    return b - (b - a) * np.geomspace(1.0 - 1e-9, 1e-5, n)


# -

# ## The ranges of the two cases, from L, M, l, m

# +
smooth, rough = make_parameters("smooth"), make_parameters("rough")
hs, hr = haff(smooth.replace(theta=15.0)), haff(rough.replace(theta=19.5))
theta0 = hs["theta0_deg"]
smooth_low = math.degrees(math.atan(math.sqrt(hs["l"] / hs["m"])))      # tan^2 = l/m: h -> 0
rough_low, rough_high = hr["case2_range_deg"]                          # L/M (h -> inf), l/m

th_s = toward(smooth_low, theta0)
th_r = toward(rough_high, rough_low)
h_s, h_r = haff_depth_curve(smooth, th_s), haff_depth_curve(rough, th_r)

print("Haff's theory (section 3), Table 1 parameters")
print(f"  smooth plane, Case 1 for {smooth_low:.3f} < theta < theta0 = {theta0:.3f} deg; "
      f"h/d(15 deg) = {hs['depth']:.3f}, 15.5 deg: case {haff(smooth.replace(theta=15.5))['case']}")
print(f"  rough plane,  Case 2 for {rough_low:.3f} < theta < {rough_high:.3f} deg; "
      f"h/d(19.5 deg) = {hr['depth']:.4f}")
for th in (10.0, 12.0, 14.0, 15.0, 15.4, 15.48):
    print(f"    smooth {th:6.2f} deg: h/d = {haff(smooth.replace(theta=th))['depth']:9.3f}")
for th in (18.4, 18.5, 19.0, 19.5, 19.9):
    print(f"    rough  {th:6.2f} deg: h/d = {haff(rough.replace(theta=th))['depth']:9.3f}")

# -

# ## The figure: depth against inclination, asymptotes dotted

# +
OUT.mkdir(parents=True, exist_ok=True)
fig = Figure(figsize=(10, 4.2), layout="constrained")
a, b = fig.subplots(1, 2)
a.plot(th_s, h_s, label="Case 1 ($I_0$), eq. (30)")
a.axvline(theta0, color="gray", ls=":", label=rf"$\theta_0$ = {theta0:.2f}$^\circ$, eq. (32)")
a.axvline(smooth_low, color="gray", ls="--",
          label=rf"$\tan^2\theta = l/m$: {smooth_low:.2f}$^\circ$")
a.plot(15.0, hs["depth"], "o", mfc="white", color="C0",
       label=f"15$^\\circ$: $h/d$ = {hs['depth']:.2f}")
a.set_title("(figure 3) smooth plane", loc="left", fontsize=10)
b.plot(th_r, h_r, color="C1", label="Case 2 ($J_0$)")
b.axvline(rough_low, color="gray", ls=":",
          label=rf"$\tan^2\theta = L/M$: {rough_low:.2f}$^\circ$")
b.axvline(rough_high, color="gray", ls="--",
          label=rf"$\tan^2\theta = l/m$: {rough_high:.2f}$^\circ$")
b.plot(19.5, hr["depth"], "o", mfc="white", color="C1",
       label=f"19.5$^\\circ$: $h/d$ = {hr['depth']:.3f}")
b.set_title("(figure 5) rough plane", loc="left", fontsize=10)
for ax in (a, b):
    ax.set_xlabel(r"inclination $\theta$ [deg]")
    ax.set_ylabel(r"depth of the flowing layer $h/d$")
    ax.set_ylim(0.0, 60.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper center")
fig.suptitle("Haff's high-density theory: depth against inclination (Anderson & Jackson 1992)")
png = figures.save(fig, OUT / "fig03_05.png")
with open(OUT / "fig03_05.csv", "w") as f:
    f.write("plane,theta_deg,depth\n")
    f.writelines(f"smooth,{t:.10g},{h:.10g}\n" for t, h in zip(th_s, h_s))
    f.writelines(f"rough,{t:.10g},{h:.10g}\n" for t, h in zip(th_r, h_r))
print(f"wrote {png} and {OUT / 'fig03_05.csv'}")

# -

# ## Checks (docs/model.md §9 and the shapes of figures 3 and 5)

# +
assert round(theta0, 2) == 15.49 and round(hs["depth"], 2) == 17.10 and hs["case"] == 1
assert haff(smooth.replace(theta=15.5))["case"] is None
assert (round(rough_low, 2), round(rough_high, 2)) == (18.39, 19.98) and hr["case"] == 2
assert np.all(np.isfinite(h_s)) and np.all(np.isfinite(h_r))
assert np.all(np.diff(h_s) > 0) and h_s[-1] > 1e2, "figure 3: h/d must rise to infinity at theta0"
assert np.all(np.diff(h_r) > 0) and h_r[-1] > 1e2, "figure 5: h/d must rise as theta falls to L/M"
assert h_s[0] < 0.1 and h_r[0] < 0.1, "the depth vanishes at tan^2 theta = l/m"
# -
