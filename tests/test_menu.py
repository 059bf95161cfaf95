"""The closure menu (granflow_fem.physics.menu, ``granflow closures``, ``--closures``).

- Every closure of the menu equals its cited formula, written out here independently (the
  original authors' grouping where it differs from OpenFOAM's), at three concentrations; numpy
  and UFL evaluation agree (the model file's probe).
- Every OpenFOAM-named closure in OpenFOAM's dimensional form reproduces the fields OpenFOAM
  v1912 wrote (benchmarks/openfoam/reference.json) to 1e-6, for every model of every family.
- Selections: names, fingerprints and metadata tell them apart, the paper's set is untouched;
  bad selections and runs that vary a held constant are refused; a model file's CLOSURES.
- The command line: ``granflow closures --json``, ``steady --closures`` gives another mdot*
  than the paper's set, an unknown name exits 2 naming the family's closures.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from granflow_fem.app import main as cli
from granflow_fem.app.options import _closures
from granflow_fem.core.errors import ParameterError
from granflow_fem.core.parameters import make_parameters
from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON
from granflow_fem.physics.menu import MENU, bind, entries, parse, select
from granflow_fem.physics.menu import openfoam
from granflow_fem.physics.modelfile import probe

from test_cli import granflow_command

REF = json.loads((Path(__file__).parents[1] / "benchmarks" / "openfoam" / "reference.json")
                 .read_text())
P = make_parameters("smooth", "frictional-collisional", theta=15.0)
NU0, E, NU_MIN = 0.65, P.e, P.nu_min
RHO_SI, SCALE_PA = 2900.0, 2.9 * 981.0 * 0.1 / 10.0       # rho_p [kg/m^3], rho_p g d [Pa]
RP = math.sqrt(math.pi)
CONCENTRATIONS = (0.1, 0.4, 0.6)
DENSE = (0.55, 0.6, 0.62)          # frictional: above nu_min, one past nu0 - alphaDeltaMin


def paper_g0(nu):
    return 1 / (1 - (nu / NU0) ** (1 / 3))


def hs_lambda(nu, L_over_d=10.0):
    return 1 + 1 / (6 * math.sqrt(2) * (nu + 1e-5) * L_over_d)


RADIAL = {
    "AndersonJackson": paper_g0,
    "CarnahanStarling": lambda nu: (1 - nu / 2) / (1 - nu) ** 3,
    "LunSavage": lambda nu: (1 - nu / NU0) ** (-2.5 * NU0),
    "SinclairJackson": lambda nu: paper_g0(min(nu, NU_MIN)),
    "MaAhmadi": lambda nu: (1 + 2.5 * nu + 4.5904 * nu**2 + 4.515439 * nu**3)
    / (1 - (nu / NU0) ** 3) ** 0.67802,
    "Torquato": lambda nu: (1 - nu / 2) / (1 - nu) ** 3 if nu < 0.49 else
    (1 - 0.245) / 0.51**3 * (NU0 - 0.49) / (NU0 - nu),
    "PercusYevick": lambda nu: (1 + nu / 2) / (1 - nu) ** 2,
}


def viscosity(name, nu, g):
    """Gidaspow (1994) and Syamlal et al. (1993) in their own grouping; HrenyaSinclair's
    kinetic part as Syamlal's times (1 + (3e-1)/(2 lambda))."""
    col = 0.8 * nu**2 * g * (1 + E) / RP
    if name == "AndersonJackson":
        return 5 * RP / 72 * ((1 + 1.6 * nu * g) ** 2 / g + 768 / (25 * math.pi) * nu**2 * g)
    if name == "Gidaspow":
        return col + 10 * RP / (96 * (1 + E) * g) * (1 + 0.8 * g * nu * (1 + E)) ** 2
    if name == "Syamlal":
        return col + RP * nu / (6 * (3 - E)) * (1 + 0.4 * (1 + E) * (3 * E - 1) * nu * g)
    if name == "HrenyaSinclair":
        lam = hs_lambda(nu)
        return (col + RP / 15 * g * (1 + E) * (3 * E - 1) * nu**2 / (3 - E)
                + RP * nu / (6 * (3 - E)) * (1 + (3 * E - 1) / (2 * lam))
                + 5 * RP / (24 * (1 + E) * (3 - E) * g * lam))
    return 0.0


def conductivity(name, nu, g):
    """Gidaspow (1994) and Syamlal et al. (1993) with eta = (1 + e)/2, in their grouping."""
    eta, k8 = (1 + E) / 2, 49 - 33 * E          # 41 - 33 eta = (49 - 33 e)/2
    if name == "AndersonJackson":
        return 25 * RP / 128 * ((1 + 2.4 * nu * g) ** 2 / g + 512 / (25 * math.pi) * nu**2 * g)
    if name == "Gidaspow":
        return (150 * RP / (384 * (1 + E) * g) * (1 + 1.2 * nu * g * (1 + E)) ** 2
                + 2 * nu**2 * g * (1 + E) / RP)
    syamlal = 15 * RP * nu / (4 * (41 - 33 * eta)) * (
        1 + 2.4 * eta**2 * (4 * eta - 3) * nu * g + 16 / (15 * math.pi) * (41 - 33 * eta) * eta * nu * g)
    if name == "Syamlal":
        return syamlal
    lam, k = hs_lambda(nu), k8 / 16
    return (syamlal - 15 / 32 * RP * nu / k
            + 15 / 16 * RP * nu * (E**2 / 2 + E / 4 - 0.75 + lam) / (k * lam)
            + 25 / 64 * RP / ((1 + E) * k * lam * g))


def one(family, name):
    return select(f"{family}={name}", P)


@pytest.mark.parametrize("nu", CONCENTRATIONS)
@pytest.mark.parametrize("name", list(RADIAL))
def test_radial(name, nu):
    assert one("radial", name).g0(nu, NU0) == pytest.approx(RADIAL[name](nu), rel=1e-13)


@pytest.mark.parametrize("nu", CONCENTRATIONS)
def test_pressure(nu):
    g = paper_g0(nu)
    expected = {"AndersonJackson": nu * (1 + 4 * nu * g),
                "Lun": nu * (1 + 4 * (1 + E) / 2 * nu * g),         # 4 eta, eta = (1 + e)/2
                "SyamlalRogersOBrien": 4 * (1 + E) / 2 * nu**2 * g}
    assert set(expected) == set(MENU["pressure"])
    for name, f1 in expected.items():
        assert one("pressure", name).f1(nu, NU0) == pytest.approx(f1, rel=1e-13), name


@pytest.mark.parametrize("nu", CONCENTRATIONS)
def test_viscosity_and_bulk_viscosity(nu):
    g = paper_g0(nu)
    for name in MENU["viscosity"]:
        if name == "none":
            continue
        cs = one("viscosity", name)
        assert cs.f2(nu, NU0) == pytest.approx(viscosity(name, nu, g), rel=1e-13), name
        bulk = 8 / (3 * RP) * nu**2 * g * (1 if name == "AndersonJackson" else (1 + E) / 2)
        assert cs.bulk_viscosity(nu, NU0) == pytest.approx(bulk, rel=1e-13), name
    none = bind([MENU["viscosity"]["none"]], {"e": E})
    assert none.f2(nu, NU0) == 0.0


@pytest.mark.parametrize("nu", CONCENTRATIONS)
def test_conductivity(nu):
    g = paper_g0(nu)
    for name in MENU["conductivity"]:
        assert one("conductivity", name).f3(nu, NU0) == pytest.approx(
            conductivity(name, nu, g), rel=1e-13), name


@pytest.mark.parametrize("nu", DENSE)
def test_frictional(nu):
    cos_t = math.cos(math.radians(15.0))
    args = (nu, NU0, NU_MIN, P.Fr_star, P.p, P.n, cos_t, P.p_f)
    jj = P.Fr_star * (nu - NU_MIN) ** 2 / (cos_t * max(NU0 - nu, 0.05) ** 5)     # pf / scale
    expected = {"AndersonJackson": P.Fr_star * (nu - NU_MIN) ** 2 / (cos_t * (NU0 - nu) ** 5),
                "JohnsonJackson": jj, "JohnsonJacksonSchaeffer": jj,
                "Schaeffer": 1e24 / SCALE_PA * (nu - NU_MIN) ** 10 / cos_t}
    for name, N_f in expected.items():
        cs = one("frictional", name)
        assert cs.frictional_normal_stress(*args) == pytest.approx(N_f, rel=1e-12), name
        assert cs.yield_stress(N_f, 0.5) == pytest.approx(N_f * math.sin(0.5))   # (13) kept
    assert one("frictional", "Schaeffer").frictional_normal_stress(0.45, *args[1:]) == 0.0


@pytest.mark.parametrize("nu", CONCENTRATIONS)
def test_wall(nu):
    g, T, u, spec, e_w = paper_g0(nu), 0.12, 0.8, 0.25, 0.91
    w = math.pi * math.sqrt(3) / (6 * NU0) * nu * g
    flux = w * (spec * u**2 - 1.5 * (1 - e_w**2) * T)                       # (18) per sqrt(T)
    slip = one("wall", "JohnsonJacksonParticleSlip")
    assert slip.wall_slip(nu, NU0, spec) == pytest.approx(spec * w, rel=1e-13)
    assert slip.wall_yield_stress(2.0, 0.2) == 0.0
    assert slip.wall_energy_flux(nu, NU0, T, u, spec, e_w) == pytest.approx(flux, rel=1e-13)
    theta = one("wall", "JohnsonJacksonParticleTheta")
    assert theta.wall_energy_flux(nu, NU0, T, u, spec, e_w) == pytest.approx(flux / RHO_SI,
                                                                              rel=1e-13)
    assert theta.wall_yield_stress(2.0, 0.2) == pytest.approx(2.0 * math.tan(0.2))
    both = select("wall=JohnsonJacksonParticleSlip,wall=JohnsonJacksonParticleTheta", P)
    assert both.wall_yield_stress(2.0, 0.2) == 0.0
    assert both.wall_energy_flux(nu, NU0, T, u, spec, e_w) == pytest.approx(flux / RHO_SI)


@pytest.mark.parametrize("closure", [c for c in entries() if not c.refused],
                         ids=lambda c: f"{c.family}={c.name}")
def test_numpy_and_ufl_agree(closure):
    probe(one(closure.family, closure.name), f"{closure.family}={closure.name}")


# --- OpenFOAM's own fields ------------------------------------------------------------------
def worst(ours, theirs) -> float:
    ours, theirs = np.asarray(ours, float), np.asarray(theirs, float)
    zero = theirs == 0
    assert np.all(ours[zero] == 0)
    return float(np.max(np.abs(ours[~zero] - theirs[~zero]) / np.abs(theirs[~zero]),
                        initial=0.0))


RUNS = [(family, model) for family, models in REF["families"].items() for model in models]


@pytest.mark.parametrize("family, model", RUNS, ids=[f"{f}={m}" for f, m in RUNS])
def test_openfoam_fields(family, model):
    rec = REF["families"][family][model]
    ours = openfoam.fields(rec["models"], REF["constants"], rec["alpha"], rec["Theta"],
                           rec["previous"]["Theta"], rec["gradU"])
    for name in ("gs0", "kappa", "lambda", "nut", "nuFric"):
        assert worst(ours[name], rec[name]) < 1e-6, name


@pytest.mark.parametrize("run", list(REF["walls"]))
def test_openfoam_wall_conditions(run):
    rec = REF["walls"][run]
    ours = openfoam.wall_fields(rec["models"], REF["constants"], rec)
    u_cell, u_wall = np.asarray(rec["U"])[:, 0], np.asarray(rec["wall"]["U"])
    assert worst(ours["U slip valueFraction"], 1 - u_wall[:, 0] / u_cell) < 1e-6
    jump = np.asarray(rec["wall"]["Theta"]) - np.asarray(rec["Theta"])
    assert worst(ours["Theta wall - cell"], jump) < 1e-6


def test_every_openfoam_model_is_on_the_menu():
    for key, family in openfoam.KEYWORDS.items():
        probed = {m for runs in REF["families"].values() for rec in runs.values()
                  for k, m in rec["models"].items() if k == key}
        assert probed <= {c.name for c in MENU[family].values() if c.openfoam or
                          family == "pressure"}, key


# --- selections -----------------------------------------------------------------------------
def test_selection_names_fingerprints_and_metadata():
    a = select("viscosity=Gidaspow,radial=CarnahanStarling", P)
    assert a.name == "radial=CarnahanStarling,viscosity=Gidaspow"
    meta = a.metadata()
    assert meta["closures"] == {"radial": ["CarnahanStarling"], "viscosity": ["Gidaspow"]}
    assert meta["constants"] == {"e": E} and meta["sha256"] == a.fingerprint()
    prints = {select(s, P).fingerprint() for s in ("radial=CarnahanStarling", "radial=LunSavage",
                                                   "viscosity=Gidaspow")}
    prints.add(select("viscosity=Gidaspow", make_parameters("smooth", e=0.8)).fingerprint())
    assert len(prints | {LUN_JOHNSON_JACKSON.fingerprint()}) == 5
    assert LUN_JOHNSON_JACKSON.metadata() == {"name": "lun-johnson-jackson",
                                              "sha256": LUN_JOHNSON_JACKSON.fingerprint()}
    paper = select(",".join(f"{f}=AndersonJackson" for f in MENU), P)
    for nu in CONCENTRATIONS:
        for key in ("g0", "f1", "f2", "f3", "bulk_viscosity", "wall_coefficient", "f6"):
            assert getattr(paper, key)(nu, NU0) == getattr(LUN_JOHNSON_JACKSON, key)(nu, NU0)


@pytest.mark.parametrize("text, words", [
    ("radial=Foo", ["unknown radial closure 'Foo'", "CarnahanStarling, LunSavage"]),
    ("radix=CarnahanStarling", ["unknown closure family 'radix'", "radial, pressure"]),
    ("radial", ["is not FAMILY=NAME"]),
    ("viscosity=none", ["refused on the chute"]),
    ("frictional=Schaeffer,frictional=JohnsonJackson", ["replace the same closures"]),
])
def test_bad_selections(text, words):
    with pytest.raises(ParameterError) as err:
        parse(text)
    assert all(w in str(err.value) for w in words), str(err.value)


def test_model_file_closures_and_varied_constants(tmp_path):
    path = tmp_path / "cs.py"
    path.write_text('NAME = "mine"\nCLOSURES = "radial=CarnahanStarling,pressure=Lun"\n\n'
                    'def f3(self, nu, nu0):\n    return 2.0 * self.g0(nu, nu0)\n')
    args = cli.build_parser().parse_args(["steady", "--depth", "9.89", "--model", str(path)])
    cs = _closures(args)
    assert cs.name == "mine" and cs.constants == {"e": E}
    assert cs.metadata()["closures"] == {"radial": ["CarnahanStarling"], "pressure": ["Lun"]}
    assert cs.f3(0.4, NU0) == 2.0 * RADIAL["CarnahanStarling"](0.4)
    both = cli.build_parser().parse_args(["steady", "--depth", "9.89", "--model", str(path),
                                          "--closures", "radial=LunSavage"])
    with pytest.raises(ParameterError, match="both select closures"):
        _closures(both)
    branch = cli.build_parser().parse_args(["branch", "--parameter", "e", "--from", "0.9",
                                            "--to", "0.95", "--closures", "pressure=Lun"])
    with pytest.raises(ParameterError, match="holds? e fixed"):
        _closures(branch)


# --- the command line -----------------------------------------------------------------------
def test_granflow_closures_json():
    proc = subprocess.run(granflow_command() + ["closures", "--json"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)["closures"]
    assert len(rows) >= 14
    names = {(r["family"], r["name"]) for r in rows}
    assert {("radial", "SinclairJackson"), ("viscosity", "Gidaspow"),
            ("frictional", "JohnsonJacksonSchaeffer"), ("wall", "JohnsonJacksonParticleTheta"),
            ("pressure", "SyamlalRogersOBrien"), ("conductivity", "HrenyaSinclair")} <= names
    assert all(r["formula"] and r["source"] for r in rows)


def test_steady_with_a_selection(capsys):
    argv = ["steady", "--depth", "9.89", "--cells", "40", "--json"]
    assert cli.main(argv) == 0
    paper = json.loads(capsys.readouterr().out)
    assert cli.main(argv + ["--closures", "radial=CarnahanStarling"]) == 0
    cs = json.loads(capsys.readouterr().out)
    assert cs["converged"] and abs(cs["mdot"] - paper["mdot"]) > 0.1
    assert cs["closures"]["name"] == "radial=CarnahanStarling"
    assert cs["closures"]["sha256"] != paper["closures"]["sha256"]


def test_unknown_closure_exits_2(capsys):
    assert cli.main(["steady", "--depth", "9.89", "--cells", "40",
                     "--closures", "radial=Foo"]) == 2
    err = capsys.readouterr().err
    assert "unknown radial closure 'Foo'" in err and "SinclairJackson" in err
