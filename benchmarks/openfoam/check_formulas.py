"""Re-evaluate every closure of FORMULAS.md on the inputs stored in reference.json.

Independent of granflow_fem: the formulas below are FORMULAS.md's, in OpenFOAM's dimensional
form (SI units, kinematic nut, nuFric and lambda in m^2/s, kappa in kg/(m s)); the closures
that reach no registered field (granular pressure, g0', pf') are in FORMULAS.md only.  For each
probed field it prints the worst relative difference |ours - OpenFOAM| / |OpenFOAM| (cells
where OpenFOAM's value is exactly 0 must be exactly 0 here too) and exits 1 if any exceeds
TOL.  Usage:  python benchmarks/openfoam/check_formulas.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

TOL = 1e-6
SMALL = 1e-15          # OpenFOAM's SMALL for double precision
SQRT_PI = np.sqrt(np.pi)
REF = json.loads((Path(__file__).resolve().parent / "reference.json").read_text())
C = REF["constants"]
RHO, D, E = C["rho"], C["d"], C["e"]
AMAX, AMIN = C["alphaMax"], C["alphaMinFriction"]
PHI = np.deg2rad(C["phi"])


# --- radialModel: g0(alpha) ----------------------------------------------------------------
def g0(model: str, a):
    if model == "CarnahanStarling":
        return 1 / (1 - a) + 3 * a / (2 * (1 - a) ** 2) + a**2 / (2 * (1 - a) ** 3)
    if model == "LunSavage":
        return (1 - a / AMAX) ** (-2.5 * AMAX)
    if model == "SinclairJackson":
        return 1 / (1 - np.cbrt(np.minimum(a, AMIN) / AMAX))
    raise KeyError(model)


# --- viscosityModel: kinetic nut [m^2/s] ----------------------------------------------------
def lamda(a):
    """HrenyaSinclair's mean-free-path factor 1 + d / (6 sqrt(2) (alpha + 1e-5) L)."""
    return 1 + D / (6 * np.sqrt(2) * (a + 1e-5)) / C["L"]


def nu_kinetic(model: str, a, theta, g):
    col = 0.8 * a**2 * g * (1 + E) / SQRT_PI
    if model == "Gidaspow":
        bracket = (col + SQRT_PI / 15 * g * (1 + E) * a**2 + SQRT_PI / 6 * a
                   + 10 / 96 * SQRT_PI / ((1 + E) * g))
    elif model == "Syamlal":
        bracket = (col + SQRT_PI / 15 * g * (1 + E) * (3 * E - 1) * a**2 / (3 - E)
                   + SQRT_PI / 6 * a / (3 - E))
    elif model == "HrenyaSinclair":
        lam = lamda(a)
        bracket = (col + SQRT_PI / 15 * g * (1 + E) * (3 * E - 1) * a**2 / (3 - E)
                   + SQRT_PI / 6 * a * (0.5 * lam + 0.25 * (3 * E - 1)) / (0.5 * (3 - E) * lam)
                   + 10 / 96 * SQRT_PI / ((1 + E) * 0.5 * (3 - E) * g * lam))
    elif model == "none":
        return np.zeros_like(a)
    else:
        raise KeyError(model)
    return D * np.sqrt(theta) * bracket


# --- conductivityModel: kappa [kg/(m s)] ----------------------------------------------------
def kappa(model: str, a, theta, g):
    col = 2 * a**2 * g * (1 + E) / SQRT_PI
    k = 49 / 16 - 33 * E / 16
    if model == "Gidaspow":
        bracket = (col + 9 / 8 * SQRT_PI * g * 0.5 * (1 + E) * a**2 + 15 / 16 * SQRT_PI * a
                   + 25 / 64 * SQRT_PI / ((1 + E) * g))
    elif model == "Syamlal":
        bracket = (col + 9 / 8 * SQRT_PI * g * 0.25 * (1 + E) ** 2 * (2 * E - 1) * a**2 / k
                   + 15 / 32 * SQRT_PI * a / k)
    elif model == "HrenyaSinclair":
        lam = lamda(a)
        bracket = (col + 9 / 8 * SQRT_PI * g * 0.25 * (1 + E) ** 2 * (2 * E - 1) * a**2 / k
                   + 15 / 16 * SQRT_PI * a * (0.5 * E**2 + 0.25 * E - 0.75 + lam) / (k * lam)
                   + 25 / 64 * SQRT_PI / ((1 + E) * k * lam * g))
    else:
        raise KeyError(model)
    return RHO * D * np.sqrt(theta) * bracket


def bulk_viscosity(a, theta, g):
    """lambda [m^2/s] = (4/3) alpha^2 d g0 (1 + e) sqrt(Theta) / sqrt(pi)."""
    return 4 / 3 * a**2 * D * g * (1 + E) * np.sqrt(theta) / SQRT_PI


# --- frictionalStressModel: pf [Pa] and nuFric [m^2/s] --------------------------------------
def frictional_pressure(model: str, a):
    if model == "Schaeffer":
        return 1e24 * np.maximum(a - AMIN, 0) ** 10
    return (C["Fr"] * np.maximum(a - AMIN, 0) ** C["eta"]
            / np.maximum(AMAX - a, C["alphaDeltaMin"]) ** C["p"])


def strain_norm(grad_u):
    """sqrt(tr(D)^2/3 - II(D)), D = symm(grad U), II = xx yy + yy zz + zz xx - xy^2 - yz^2 - zx^2."""
    g = np.asarray(grad_u).reshape(-1, 3, 3)
    d = 0.5 * (g + np.swapaxes(g, 1, 2))
    tr = d[:, 0, 0] + d[:, 1, 1] + d[:, 2, 2]
    ii = (d[:, 0, 0] * d[:, 1, 1] + d[:, 1, 1] * d[:, 2, 2] + d[:, 0, 0] * d[:, 2, 2]
          - d[:, 0, 1] ** 2 - d[:, 1, 2] ** 2 - d[:, 0, 2] ** 2)
    return np.sqrt(tr**2 / 3 - ii)


def nu_frictional(model: str, a, grad_u):
    pf = frictional_pressure(model, a) / RHO
    if model == "JohnsonJackson":
        return 0.5 * pf * np.sin(PHI)                 # times 1 s: no strain rate
    return np.where(a > AMIN, 0.5 * pf * np.sin(PHI) / (strain_norm(grad_u) + SMALL), 0.0)


def fields(rec: dict) -> dict:
    """Every registered field of one run, from its alpha, Theta (and previous Theta), grad U."""
    m = rec["models"]
    a = np.maximum(np.asarray(rec["alpha"]), 0)
    theta = np.asarray(rec["Theta"])
    g = g0(m["radialModel"], a)
    nu_k = np.minimum(nu_kinetic(m["viscosityModel"], a, theta, g), C["maxNut"])
    nu_f = np.minimum(nu_frictional(m["frictionalStressModel"], np.asarray(rec["alpha"]),
                                    rec["gradU"]), C["maxNut"] - nu_k)
    return {
        "gs0": g,
        # kappa is set before the Theta solve of the step, from the previous step's Theta
        "kappa": kappa(m["conductivityModel"], a, np.asarray(rec["previous"]["Theta"]), g),
        "lambda": bulk_viscosity(a, theta, g),
        "nuFric": nu_f,
        "nut": nu_k + nu_f,
    }


def wall_checks(rec: dict) -> dict:
    """JohnsonJacksonParticleSlip (U) and JohnsonJacksonParticleTheta on the cubes' bottoms."""
    w, prev = rec["wall"], rec["previous"]["wall"]
    spec, ew, delta = rec["specularityCoefficient"], rec["restitutionCoefficient"], rec["deltaCoeff"]
    u_cell = np.asarray(rec["U"])[:, 0]               # tangential (x) part; n = (0, -1, 0)
    u_wall = np.asarray(w["U"])
    # slip: evaluated in the U solve, with this step's alpha and the previous step's
    # boundary gs0, nut, nuFric and Theta
    c = (np.pi * np.asarray(w["alpha"]) * np.asarray(prev["gs0"]) * spec
         * np.sqrt(3 * np.asarray(prev["Theta"]))
         / np.maximum(6 * (np.asarray(prev["nut"]) - np.asarray(prev["nuFric"])) * AMAX, SMALL))
    vf = c / (c + delta)
    out = {"U slip valueFraction": (vf, 1 - u_wall[:, 0] / u_cell),
           "U normal component": (np.zeros(len(vf)), u_wall[:, 1])}
    # Theta: evaluated in the Theta solve, with this step's kappa, gs0, alpha and boundary U
    # and the previous step's cell Theta; the value uses this step's cell Theta
    theta_old, theta_new = np.asarray(rec["previous"]["Theta"]), np.asarray(rec["Theta"])
    a, g, k = (np.asarray(w[f]) for f in ("alpha", "gs0", "kappa"))
    usq = np.sum(u_wall**2, axis=1)
    if ew != 1:
        ref = 2 / 3 * spec * usq / (1 - ew**2)
        c = (np.pi * a * g * (1 - ew**2) * np.sqrt(3 * theta_old)
             / np.maximum(4 * k * AMAX, SMALL))
        vf = c / (c + delta)
        jump = vf * ref + (1 - vf) * theta_new - theta_new
    else:
        grad = ((a - SMALL >= 0) * np.pi * spec * a * g * np.sqrt(3 * theta_old) * usq
                / np.maximum(6 * k * AMAX, SMALL))
        jump = grad / delta
    out["Theta wall - cell"] = (jump, np.asarray(w["Theta"]) - theta_new)
    return out


def worst(ours, theirs) -> float:
    ours, theirs = np.asarray(ours, float), np.asarray(theirs, float)
    zero = theirs == 0
    if np.any(ours[zero] != 0):
        return np.inf
    if np.all(zero):
        return 0.0
    return float(np.max(np.abs(ours[~zero] - theirs[~zero]) / np.abs(theirs[~zero])))


def main() -> int:
    print(f"OpenFOAM {REF['openfoam']}, {REF['solver']}; worst relative difference per field")
    bad = 0
    for family, models in REF["families"].items():
        for model, rec in models.items():
            ours = fields(rec)
            diffs = {f: worst(ours[f], rec[f]) for f in ours}
            bad += sum(v > TOL for v in diffs.values())
            print(f"{family:22s} {model:24s} "
                  + "  ".join(f"{f} {v:.1e}" for f, v in diffs.items()))
    for name, rec in REF["walls"].items():
        for label, (ours, theirs) in wall_checks(rec).items():
            v = float(np.max(np.abs(theirs))) if label.endswith("component") else worst(ours, theirs)
            bad += v > TOL
            print(f"wall {name:17s} {label:24s} {v:.1e}")
    print("all fields within" if not bad else f"{bad} fields beyond", f"{TOL:g}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
