"""Closure sets and model files (granflow_fem.physics.closures, .modelfile).

- The paper's set equals the formulas of Anderson & Jackson (1992) section 2, (14), (17)-(19)
  written out here independently, at three concentrations; numpy and UFL evaluation agree.
- Replacing g0 (by ``replace`` or a subclass) changes f1, f2, f3, f5, the bulk viscosity and
  the wall laws consistently; fingerprints and metadata tell sets apart and are stable.
- A model file with the Carnahan-Starling g0 gives another mdot* at Table 3's h/d 9.89 than the
  paper's set, one that re-declares the paper's g0 the same; the walk cache keeps them apart.
- Model files that cannot be used raise ModelFileError (a ParameterError) in one line naming the
  file and the function.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import pytest
import ufl

import basix.ufl
from granflow_fem.core.errors import ModelFileError, ParameterError
from granflow_fem.core.parameters import make_parameters
from granflow_fem.physics.closures import CLOSURES, FAMILIES, LUN_JOHNSON_JACKSON, ClosureSet
from granflow_fem.physics.modelfile import load_model, probe

paper = LUN_JOHNSON_JACKSON
NU0 = 0.65
CS_FILE = Path(__file__).parents[1] / "demos" / "models" / "carnahan_starling.py"
PAPER_G0 = "def g0(nu, nu0):\n    return 1.0 / (1.0 - (nu / nu0) ** (1.0 / 3.0))\n"


def written_out(nu: float, nu0: float, g: float, e: float = 0.91) -> dict[str, float]:
    """The closures at nu from the paper's formulas with g0 = g (section 2, (8), (19))."""
    rp = math.sqrt(math.pi)
    f2 = 5 * rp / 72 * ((1 + 8 / 5 * nu * g) ** 2 / g + 768 / (25 * math.pi) * nu**2 * g)
    f3 = 25 * rp / 128 * ((1 + 12 / 5 * nu * g) ** 2 / g + 512 / (25 * math.pi) * nu**2 * g)
    return {"f1": nu * (1 + 4 * nu * g), "f2": f2, "f3": f3,
            "f5": 12 / rp * (1 - e**2) * nu**2 * g,
            "bulk_viscosity": 8 / (3 * rp) * nu**2 * g,
            "wall_coefficient": math.pi * math.sqrt(3) / (6 * nu0) * nu * g,   # c nu sqrt(3) g0
            "f6": math.pi * math.sqrt(3) * nu * g / (4 * nu0 * f3),
            "f7": math.pi * nu * g / (2 * math.sqrt(3) * nu0 * f3),
            "f8": math.pi * nu * g / (2 * math.sqrt(3) * nu0 * f2)}


def evaluated(closures: ClosureSet, nu: float, nu0: float, e: float = 0.91) -> dict[str, float]:
    return {k: float(getattr(closures, k)(nu, nu0, e) if k == "f5" else
                     getattr(closures, k)(nu, nu0))
            for k in ("f1", "f2", "f3", "f5", "bulk_viscosity", "wall_coefficient",
                      "f6", "f7", "f8")}


@pytest.mark.parametrize("nu", [0.1, 0.4, 0.6])
def test_paper_set_is_the_papers_formulas(nu):
    g = 1 / (1 - (nu / NU0) ** (1 / 3))
    assert paper.g0(nu, NU0) == pytest.approx(g, rel=1e-15)
    assert evaluated(paper, nu, NU0) == pytest.approx(written_out(nu, NU0, g), rel=1e-14)
    p = make_parameters("smooth", "frictional-collisional", theta=15.0)
    cos_t, phi, delta = math.cos(math.radians(15.0)), math.radians(p.phi), math.radians(p.delta)
    N_f = p.p_f * p.Fr_star * max(nu - p.nu_min, 0.0) ** p.p / (cos_t * (NU0 - nu) ** p.n)  # (14)
    assert paper.frictional_normal_stress(nu, NU0, p.nu_min, p.Fr_star, p.p, p.n, cos_t,
                                          p.p_f) == pytest.approx(N_f, rel=1e-14, abs=0.0)
    assert paper.yield_stress(N_f, phi) == pytest.approx(N_f * math.sin(phi), rel=1e-15)  # (13)
    assert paper.wall_yield_stress(N_f, delta) == pytest.approx(N_f * math.tan(delta), rel=1e-15)
    assert paper.surface_load(nu, NU0, 2 / 3) == pytest.approx(math.pi / 6 * (nu / NU0) ** (2 / 3))
    T, u, spec, e_w = 0.12, 0.8, 0.25, 0.91
    c = math.pi / (6 * NU0)                                                # (19)
    slip = c * spec * nu * math.sqrt(3) * g                                # (17) per sqrt(T) u
    assert paper.wall_slip(nu, NU0, spec) == pytest.approx(slip, rel=1e-14)
    flux = (c * spec * nu * u**2 * math.sqrt(3 * T) * g                   # (18), a = c
            - c * nu * (3 * T) ** 1.5 * (1 - e_w**2) * g / 2) / math.sqrt(T)
    assert paper.wall_energy_flux(nu, NU0, T, u, spec, e_w) == pytest.approx(flux, rel=1e-13)


def test_numpy_and_ufl_agree():
    """Each closure as a UFL expression of the coordinate, evaluated pointwise, gives the numpy
    values (the probe of a model file; here also f1 and wall_energy_flux written out)."""
    probe(paper, "the paper's set")
    domain = ufl.Mesh(basix.ufl.element("Lagrange", "interval", 1, shape=(1,)))
    x = ufl.SpatialCoordinate(domain)[0]
    nu_ufl, T_ufl = NU0 * x, 0.1 + x
    for t in (0.2, 0.5, 0.9):
        assert float(paper.f1(nu_ufl, NU0)((t,))) == pytest.approx(paper.f1(NU0 * t, NU0),
                                                                   rel=1e-14)
        flux = paper.wall_energy_flux(nu_ufl, NU0, T_ufl, 2 * x, 0.25, 0.91)
        assert float(flux((t,))) == pytest.approx(
            paper.wall_energy_flux(NU0 * t, NU0, 0.1 + t, 2 * t, 0.25, 0.91), rel=1e-13)


def doubled_g0(nu, nu0):
    return 2.0 / (1.0 - (nu / nu0) ** (1.0 / 3.0))


class Doubled(ClosureSet):
    name = "doubled"

    def g0(self, nu, nu0):
        return doubled_g0(nu, nu0)


@pytest.mark.parametrize("closures", [paper.replace("doubled", g0=doubled_g0), Doubled()],
                         ids=["replace", "subclass"])
def test_replacing_g0_changes_what_is_built_on_it(closures):
    for nu in (0.1, 0.4, 0.6):
        g = doubled_g0(nu, NU0)
        assert closures.g0(nu, NU0) == g
        assert evaluated(closures, nu, NU0) == pytest.approx(written_out(nu, NU0, g), rel=1e-14)
        assert closures.f1(nu, NU0) != paper.f1(nu, NU0)
        assert closures.wall_slip(nu, NU0, 0.25) == pytest.approx(
            0.25 * written_out(nu, NU0, g)["wall_coefficient"], rel=1e-15)
    # what does not depend on g0 is the paper's
    assert closures.surface_load(0.5, NU0, 2 / 3) == paper.surface_load(0.5, NU0, 2 / 3)
    assert closures.fingerprint() != paper.fingerprint()
    assert closures.metadata() == {"name": "doubled", "sha256": closures.fingerprint()}


def test_families_cover_every_closure_once():
    assert sorted(CLOSURES) == sorted(set(CLOSURES))
    assert FAMILIES["radial"] == ("g0",) and CLOSURES[0] == "g0"
    assert all(callable(getattr(paper, k)) for k in CLOSURES)


def test_a_closure_taking_the_set_reaches_the_others():
    def f1(self, nu, nu0):                 # a pressure without the kinetic part
        return 4.0 * nu**2 * self.g0(nu, nu0)

    dense = paper.replace("dense-pressure", f1=f1)
    assert dense.f1(0.5, NU0) == pytest.approx(4 * 0.25 * paper.g0(0.5, NU0), rel=1e-15)
    assert dense.f2(0.5, NU0) == paper.f2(0.5, NU0)


def test_fingerprint_and_metadata_of_a_model_file(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text(PAPER_G0)
    b.write_text("NAME = 'paper again'\n" + PAPER_G0)
    first, again, named = load_model(a), load_model(a), load_model(b)
    assert first.fingerprint() == again.fingerprint() != paper.fingerprint()
    assert named.name == "paper again" and first.name == "a"
    meta = first.metadata()
    assert meta["name"] == "a" and meta["file"] == str(a)
    assert meta["sha256"] == hashlib.sha256(PAPER_G0.encode()).hexdigest()
    assert paper.fingerprint() == ClosureSet().fingerprint()       # stable, one per definition


def test_a_model_file_with_backend_and_self(tmp_path):
    path = tmp_path / "smooth_onset.py"
    path.write_text("from granflow_fem.physics.closures import backend\n\n\n"
                    "def _onset(x, m):\n    return 1.0 - m.exp(-x)\n\n\n"
                    "def f5(self, nu, nu0, e):\n"
                    "    return 0.5 * self.g0(nu, nu0) * (1.0 - e**2) * nu**2\n\n\n"
                    "def frictional_normal_stress(nu, nu0, nu_min, Fr_star, p, n, cos_theta, p_f):\n"
                    "    m = backend(nu, p_f)\n"
                    "    return p_f * Fr_star * _onset(m.max0(nu - nu_min), m) / "
                    "(cos_theta * (nu0 - nu) ** n)\n")
    closures = load_model(path)
    assert closures.name == "smooth_onset"
    assert closures.f5(0.5, NU0, 0.9) == pytest.approx(0.5 * paper.g0(0.5, NU0) * 0.19 * 0.25)
    assert closures.frictional_normal_stress(0.4, NU0, 0.5, 1e-3, 2, 5, 1.0, 1.0) == 0.0


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    return tmp_path_factory.mktemp("walks")


def mdot(closures: ClosureSet, walks: Path, monkeypatch) -> tuple[float, set[str]]:
    """mdot* at Table 3's h/d 9.89 on 40 cells and the walk files present after the solve."""
    from granflow_fem.chute import steady
    from granflow_fem.discretize.model import Discretization

    monkeypatch.setattr(steady, "WALKS", walks)
    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    chute = steady.SteadyStates(params, Discretization(cells=40), closures=closures)
    value = chute.solve("depth", 9.89).values["mdot"]
    return value, {f.name for f in walks.iterdir()}


def test_carnahan_starling_model_file_changes_mdot(tmp_path, walks, monkeypatch):
    base, walked = mdot(paper, walks, monkeypatch)
    cs, walked_cs = mdot(load_model(CS_FILE), walks, monkeypatch)
    assert walked and walked_cs > walked           # a walk of its own, not the paper's
    assert abs(cs / base - 1.0) > 0.1               # 1.08 against 4.12 at 200 cells
    same = tmp_path / "paper_g0.py"
    same.write_text(PAPER_G0)
    again, walked_again = mdot(load_model(same), walks, monkeypatch)
    assert again == base and walked_again > walked_cs


def test_locked_flow_takes_the_set():
    from granflow_fem.physics.analytic import locked_flow

    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    assert locked_flow(params, 9.89, closures=paper) == locked_flow(params, 9.89)
    assert locked_flow(params, 9.89, closures=Doubled())["mdot"] != locked_flow(params, 9.89)["mdot"]


BAD = {
    "missing": ("NAME = 'nothing'\n", "defines no closure"),
    "misspelt": ("def go(nu, nu0):\n    return 1.0\n", "function go is not a closure (did you "
                 "mean g0?"),
    "not_callable": ("g0 = 3.0\n", "g0 is not callable"),
    "signature": ("def g0(nu):\n    return 1.0 / (1.0 - nu)\n", "g0(nu) has the wrong arguments"),
    "syntax": ("def g0(nu, nu0)\n    return 1.0\n", "syntax error at line 1"),
    "raising_on_load": ("import no_such_module\n", "raises when run: ModuleNotFoundError"),
    "raising": ("def g0(nu, nu0):\n    raise RuntimeError('no g0 here')\n",
                "g0 raises on numpy arrays: RuntimeError: no g0 here"),
    "numpy_on_ufl": ("import numpy as np\n\ndef g0(nu, nu0):\n    return 1 + np.sqrt(nu)\n",
                     "g0 raises on UFL expressions: TypeError"),
    "infinite": ("def g0(nu, nu0):\n    return 1e308 * (1e308 + nu)\n",
                 "g0 returns non-finite values on the probe"),
    "nan": ("def g0(nu, nu0):\n    return (nu - 0.3 * nu0) ** 0.5 + 1.0\n",
            "g0 returns non-finite values on the probe (first at nu = 0.00325"),
    "numpy_only": ("import numpy as np\n\ndef f2(nu, nu0):\n    return np.ones_like(nu)\n",
                   "f2 returns a ndarray on UFL expressions"),
    "derived_fails": ("def g0(nu, nu0):\n    return 0.0 * nu\n",
                      "f2 (using the file's g0) returns non-finite values"),
}


@pytest.mark.parametrize("kind", BAD)
def test_bad_model_files_are_refused_naming_file_and_function(kind, tmp_path):
    text, expected = BAD[kind]
    path = tmp_path / f"{kind}.py"
    path.write_text(text)
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    message = str(info.value)
    assert isinstance(info.value, ParameterError)
    assert message.startswith(f"model file {path}: ") and "\n" not in message
    assert expected in message, message


def test_unreadable_model_file(tmp_path):
    with pytest.raises(ModelFileError, match="cannot be read"):
        load_model(tmp_path / "absent.py")


def test_a_checkpoint_names_its_closure_set(tmp_path):
    """A transient checkpoint holds the set's metadata; another set refuses to continue it."""
    from granflow_fem.chute.transient import Transient
    from granflow_fem.discretize.model import ChuteModel, Discretization

    params = make_parameters("smooth", "frictional-collisional", theta=15.0)
    cs = load_model(CS_FILE)
    flow = Transient(ChuteModel(params, Discretization(cells=8), closures=cs))
    flow.rest(1.0)
    path = tmp_path / "cs.npz"
    flow.save(path)
    flow.load(path)
    paper_flow = Transient(ChuteModel(params, Discretization(cells=8)))
    with pytest.raises(ValueError, match="other physics.*closures.*'carnahan-starling'"):
        paper_flow.load(path)


MODEL_COMMANDS = {"steady": ["--depth", "9.89"], "stability": ["--depth", "9.89"],
                  "branch": ["--from", "2", "--to", "3"], "atlas": ["--from", "15", "--to", "15.1"],
                  "transient": ["--holdup", "3", "--from", "rest", "--t-final", "1"]}


@pytest.mark.parametrize("command", sorted(MODEL_COMMANDS))
def test_every_command_refuses_a_bad_model_file_in_one_line(tmp_path, capsys, command) -> None:
    """--model on steady, branch, transient, stability and atlas: a model file that raises is
    refused before any work, exit 2, one line naming the file and the function; nothing
    written."""
    from granflow_fem.app.main import main

    bad = tmp_path / "bad.py"
    bad.write_text("def f2(nu, nu0):\n    raise RuntimeError('no viscosity')\n")
    out = ["--out", str(tmp_path / "out")] if command in ("branch", "atlas") else []
    assert main([command, *MODEL_COMMANDS[command], "--cells", "20", "--model", str(bad),
                 *out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "f2" in err[0], err
    assert not (tmp_path / "out").exists()


def test_steady_command_with_a_model_file_records_it(tmp_path, capsys) -> None:
    """`granflow steady --model FILE`: the Carnahan-Starling g0 gives another mdot* than the
    paper's set at h/d 9.89, and the JSON names the model and the hash of its text."""
    import json

    from granflow_fem.app.main import main

    argv = ["steady", "--depth", "9.89", "--cells", "40", "--json"]
    assert main(argv) == 0
    paper = json.loads(capsys.readouterr().out)
    assert main(argv + ["--model", str(CS_FILE)]) == 0
    cs = json.loads(capsys.readouterr().out)
    assert cs["mdot"] < 0.5 * paper["mdot"]
    assert paper["closures"]["name"] == LUN_JOHNSON_JACKSON.name
    assert cs["closures"]["name"] == "carnahan-starling"
    assert cs["closures"]["sha256"] == hashlib.sha256(CS_FILE.read_bytes()).hexdigest()
