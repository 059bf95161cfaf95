# # A closure of your own: the Carnahan-Starling radial distribution function
#
# ## What this demo shows
# The closures of the model (docs/model.md §2-4) form one object, a closure set; the paper's is
# Lun et al. (1984) with the wall laws of Johnson & Jackson (1987).  A model file, a short Python
# file beside this demo (`models/carnahan_starling.py`), replaces one closure of it, the radial
# distribution function at contact,
#
# $$ g_0 = \frac{1}{1 - (\nu/\nu_0)^{1/3}} \quad\longrightarrow\quad
#    g_0 = \frac{1 - x/2}{(1 - x)^3}, \quad x = \nu/\nu_0 , $$
#
# the Carnahan-Starling form with the packing limit rescaled to nu0.  Every closure built on g0
# follows it: the pressure f1 = nu (1 + 4 nu g0), the viscosity f2, the conductivity f3, the
# dissipation f5 and the wall laws (17)-(18).  The demo loads the file (which checks it on numpy
# arrays and UFL expressions), solves the steady state at Table 3's point (smooth plane, 15 deg,
# frictional-collisional, h/d = 9.89) with both sets from a cold start, and compares them.
#
# Outputs: out/custom_closure.json (both states, the sets' names and hashes).
#
# ## Implementation

# +
import json
import os
import time
from pathlib import Path

import numpy as np

from granflow_fem.chute.steady import SteadyStates
from granflow_fem.core.parameters import make_parameters
from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON
from granflow_fem.physics.modelfile import load_model

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
MODEL = Path(__file__).parent / "models" / "carnahan_starling.py"
DEPTH = 9.89

# -

# ## The two closure sets
# `load_model` runs the file, takes its `g0` in place of the paper's and probes the whole set;
# a file it cannot use is refused with a ModelFileError naming the file and the function.

# +
params = make_parameters("smooth", "frictional-collisional", theta=15.0)
paper = LUN_JOHNSON_JACKSON
custom = load_model(MODEL)
nu = np.array([0.3, 0.5, 0.566, 0.6])
print(f"{'nu':>6} | {'g0 ' + paper.name:>24} {'g0 ' + custom.name:>22} | {'f1 paper':>9} "
      f"{'f1 CS':>9}")
for v, g_p, g_c, f_p, f_c in zip(nu, paper.g0(nu, params.nu0), custom.g0(nu, params.nu0),
                                 paper.f1(nu, params.nu0), custom.f1(nu, params.nu0)):
    print(f"{v:>6.3f} | {g_p:>24.4f} {g_c:>22.4f} | {f_p:>9.4f} {f_c:>9.4f}")

# -

# ## The steady state at h/d = 9.89 with each set
# `SteadyStates(params, closures=...)` builds the residual from the set; the cold start,
# continuation
# and walk cache are the same for every set (the cache key holds the set's fingerprint).

# +
states = {}
for closures in (paper, custom):
    t0 = time.perf_counter()
    values = SteadyStates(params, closures=closures).solve("depth", DEPTH).values
    states[closures.name] = dict(values, wall_time_s=time.perf_counter() - t0)

print(f"\nsteady state at h/d = {DEPTH} (smooth plane, 15 deg, frictional-collisional)")
print(f"{'':>10} | {paper.name:>20} {custom.name:>18}")
for key, label in (("mdot", "mdot*"), ("nu_mean", "nu"), ("T_base", "T0*"),
                   ("u_slip", "u_sl*"), ("u_surface", "u_L*"), ("holdup", "H")):
    print(f"{label:>10} | {states[paper.name][key]:>20.5f} {states[custom.name][key]:>18.5f}")
ratio = states[custom.name]["mdot"] / states[paper.name]["mdot"]
print(f"mdot* with {custom.name}: {ratio:.3f} times the paper's "
      f"({states[paper.name]['wall_time_s'] + states[custom.name]['wall_time_s']:.1f} s)")

OUT.mkdir(parents=True, exist_ok=True)
with open(OUT / "custom_closure.json", "w") as f:
    json.dump({"depth": DEPTH, "closures": [paper.metadata(), custom.metadata()],
               "states": states}, f, indent=1, default=float)
print(f"wrote {OUT / 'custom_closure.json'}")
# the stronger divergence of g0 raises the collisional dissipation f5 ~ nu^2 g0 in the dense
# block: a cooler, slower layer
assert abs(ratio - 1.0) > 0.1, "the Carnahan-Starling g0 should change mdot* at Table 3"
# -
