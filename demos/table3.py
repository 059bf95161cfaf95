# # Table 3 of Anderson & Jackson (1992): the locked flow at h/d = 9.89
#
# ## What this demo shows
# The frictional-collisional theory on the smooth plane (Table 1) inclined at 15 degrees, at depth
# h/d = 9.89: a dense block sliding over a thin shear layer at the plane.  The paper compares its
# full numerical solution with the explicit locked-flow solution of its Appendix (A9)-(A22).  This
# demo computes both - the finite-element steady state from a cold start (continuation from a thin
# layer) and the explicit formulas - and prints them beside the paper's columns.
#
# Outputs: out/table3.csv and out/table3.json (the profiles of the steady state included).
#
# ## Implementation

# +
import json
import os
import time
from pathlib import Path

from granflow_fem.physics.analytic import locked_flow
from granflow_fem.chute.steady import SteadyStates
from granflow_fem.core.parameters import make_parameters

OUT = Path(os.environ.get("GRANFLOW_OUT", "out"))
DEPTH = 9.89
# paper, Table 3: (numerical, explicit)
PAPER = {"nu_mean": (0.567, 0.566), "T_base": (0.1192, 0.1195), "u_slip": (0.4256, 0.4236),
         "Y_L": (0.07, 0.0744), "u_surface": (0.4601, 0.4445), "mdot": (4.058, 3.980)}
LABELS = {"nu_mean": "nu", "T_base": "T0*", "u_slip": "u_sl*", "Y_L": "Y_L", "u_surface": "u_L*",
          "mdot": "mdot*"}

# -

# ## The steady state by finite elements, and the explicit solution

# +
params = make_parameters("smooth", "frictional-collisional", theta=15.0)
t0 = time.perf_counter()
chute = SteadyStates(params)
fem_values = chute.solve("depth", DEPTH).values
elapsed = time.perf_counter() - t0
explicit = locked_flow(params, DEPTH)

# -

# ## Y_L of the FE solution: where u* has made 90 % of its rise from the plane (docs/model.md §9)

# +
prof = chute.model.profiles()
rise = prof["u_star"] - prof["u_star"][0]
fem_values["Y_L"] = float(prof["y_over_h"][(rise >= 0.9 * rise[-1]).argmax()])

# -

# ## The table

# +
print(f"Table 3: smooth plane, 15 deg, h/d = {DEPTH} (FE solve {elapsed:.1f} s, "
      f"{chute.model.disc.cells} P{chute.model.disc.degree} cells)")
print(f"{'':>6} | {'paper num.':>10} {'granflow FE':>11} {'diff':>7} | "
      f"{'paper expl.':>11} {'granflow':>9} {'diff':>7}")
rows = []
for key, (num, exp) in PAPER.items():
    fe, ex = fem_values[key], explicit[key]
    print(f"{LABELS[key]:>6} | {num:>10.4g} {fe:>11.4f} {100 * (fe / num - 1):>6.2f}% | "
          f"{exp:>11.4g} {ex:>9.4f} {100 * (ex / exp - 1):>6.2f}%")
    rows.append((LABELS[key], num, fe, exp, ex))
worst = max(abs(fem_values[k] / PAPER[k][0] - 1) for k in PAPER if k != "Y_L")
print(f"largest FE difference from the paper's numerical column (Y_L aside): {100 * worst:.2f} %")

OUT.mkdir(parents=True, exist_ok=True)
with open(OUT / "table3.csv", "w") as f:
    f.write("quantity,paper_numerical,granflow_fem,paper_explicit,granflow_explicit\n")
    f.writelines(f"{r[0]},{r[1]},{r[2]:.6g},{r[3]},{r[4]:.6g}\n" for r in rows)
with open(OUT / "table3.json", "w") as f:
    json.dump({"fem": fem_values, "explicit": explicit,
               "profiles": {k: prof[k].tolist() for k in ("y_over_h", "nu", "u_star", "T")}},
              f, indent=1)
print(f"wrote {OUT / 'table3.csv'} and {OUT / 'table3.json'}")
assert worst < 0.02, "FE solution differs from Table 3 by more than 2 %"
# -
