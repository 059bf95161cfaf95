"""Parameters, Table 1, unit conversion and validation (docs/model.md §1): the values against
the paper's Table 1 and the derived groups (C, D, B = tan theta, Fr*) against their formulas
written out here; SI input against the cgs values; out-of-range input refused by name."""

import math

import pytest

from granflow_fem.core.parameters import Parameters, make_parameters
from granflow_fem.core.errors import ParameterError

# paper Table 1 (cgs, angles in degrees); nu_min = 0.5 from JNJ90 / MFIX (docs/model.md §1)
TABLE1 = {
    "smooth": dict(e=0.91, e_w=0.91, phi=28.5, delta=12.3, specularity=0.25),
    "rough": dict(e=0.91, e_w=0.80, phi=12.3, delta=28.5, specularity=0.85),
}
COMMON = dict(nu0=0.65, rho_p=2.9, d=0.1, Fr=0.5, p=2.0, n=5.0, nu_min=0.5, g=981.0)


@pytest.mark.parametrize("plane", ["smooth", "rough"])
def test_table1_values(plane):
    p = make_parameters(plane)
    for name, value in {**TABLE1[plane], **COMMON}.items():
        assert getattr(p, name) == value, name
    assert p.theta == 15.0
    assert p.p_f == 1.0                          # frictional-collisional is the default theory
    assert p.k_surface == pytest.approx(2.0 / 3.0, rel=1e-15)
    # dimensionless groups (A8)
    assert p.C == pytest.approx(1.0 - TABLE1[plane]["e_w"] ** 2, rel=1e-14)
    assert p.D == TABLE1[plane]["specularity"]
    assert make_parameters(plane, theta=19.5).B == pytest.approx(math.tan(math.radians(19.5)),
                                                                 rel=1e-14)


@pytest.mark.parametrize("plane", ["smooth", "rough"])
def test_fr_star(plane):
    p = make_parameters(plane)
    assert p.Fr_star == pytest.approx(0.5 / (2.9 * 981.0 * 0.1), rel=1e-14)
    # the paper's 1.757e-3 to 4 digits (the exact value 1.75753e-3 is truncated there)
    assert abs(p.Fr_star - 1.757e-3) < 1e-6


@pytest.mark.parametrize("theory, p_f", [("collisional", 0.0), ("frictional-collisional", 1.0)])
def test_theory_sets_pf(theory, p_f):
    assert make_parameters("smooth", theory).p_f == p_f
    assert make_parameters("smooth", theory, p_f=0.3).p_f == 0.3   # explicit override wins


def test_si_input_converts_to_cgs():
    si = make_parameters("smooth", units="si", rho_p=2900.0, d=0.001, Fr=0.05, g=9.81)
    cgs = make_parameters("smooth")
    for name, value in dict(rho_p=2.9, d=0.1, Fr=0.5, g=981.0).items():
        assert getattr(si, name) == pytest.approx(value, rel=1e-12), name
        assert getattr(si, name) == pytest.approx(getattr(cgs, name), rel=1e-12), name
    assert si.Fr_star == pytest.approx(cgs.Fr_star, rel=1e-12)
    # dimensionless inputs are not scaled by the unit system
    assert make_parameters("smooth", units="si", theta=20.0, e=0.8).e == 0.8
    assert make_parameters("smooth", units="si", theta=20.0).theta == 20.0


def test_overrides_none_ignored_and_replace():
    p = make_parameters("rough", theta=19.5, e=None)
    assert p.e == 0.91 and p.theta == 19.5
    q = p.replace(e=0.8)
    assert q.e == 0.8 and q.e_w == 0.80 and p.e == 0.91


BAD = [
    ("e", 0.0), ("e", 1.5), ("e", -0.1), ("e", math.nan),
    ("e_w", 0.0), ("e_w", 1.01),
    ("nu0", 0.0), ("nu0", 0.75), ("nu0", -0.2),
    ("theta", 0.0), ("theta", 90.0), ("theta", -5.0), ("theta", 120.0),
    ("d", -0.1), ("d", 0.0), ("rho_p", -2.9), ("rho_p", 0.0),
    ("nu_min", 0.65), ("nu_min", 0.7), ("nu_min", -0.1),
    ("p_f", -0.01), ("p_f", 1.5),
    ("specularity", 1.2), ("g", 0.0), ("Fr", -1.0), ("eps", 0.0), ("phi", 90.0),
]


@pytest.mark.parametrize("name, value", BAD)
def test_out_of_range_raises_naming_parameter(name, value):
    with pytest.raises(ParameterError, match=rf"^{name} = ") as info:
        make_parameters("smooth", **{name: value})
    assert "outside" in str(info.value)
    # the dataclass itself and replace() validate too
    with pytest.raises(ParameterError, match=rf"^{name} = "):
        Parameters(**{name: value})
    with pytest.raises(ParameterError, match=rf"^{name} = "):
        make_parameters("smooth").replace(**{name: value})


@pytest.mark.parametrize("name, value", [("e", 1.0), ("nu0", 0.74), ("p_f", 0.0), ("p_f", 1.0),
                                         ("nu_min", 0.0), ("theta", 89.9), ("specularity", 0.0)])
def test_boundary_values_accepted(name, value):
    assert getattr(make_parameters("smooth", **{name: value}), name) == value


def test_si_validation_names_parameter():
    with pytest.raises(ParameterError, match=r"^rho_p = "):
        make_parameters("smooth", units="si", rho_p=-2900.0)


def test_parameter_error_is_value_error():
    assert issubclass(ParameterError, ValueError)


@pytest.mark.parametrize("kwargs, word", [
    (dict(plane="wavy"), "plane"),
    (dict(theory="kinetic"), "theory"),
    (dict(units="imperial"), "units"),
    (dict(foo=1.0), "foo"),
    (dict(Theta=15.0), "Theta"),
])
def test_unknown_names_raise(kwargs, word):
    with pytest.raises(ParameterError, match=word):
        make_parameters(**kwargs)
