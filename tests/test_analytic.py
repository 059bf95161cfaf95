"""Checks of granflow_fem.analytic against the paper's numbers (docs/model.md §9)."""

import math

import numpy as np
import pytest

from granflow_fem.physics import analytic
from granflow_fem.core.parameters import make_parameters

TABLE3_EXPLICIT = {"nu_mean": (0.566, 3), "T_base": (0.1195, 4), "u_slip": (0.4236, 4),
                   "Y_L": (0.0744, 4), "u_surface": (0.4445, 4), "mdot": (3.980, 3)}


@pytest.fixture(scope="module")
def smooth():
    return make_parameters("smooth", theta=15.0)


@pytest.fixture(scope="module")
def rough():
    return make_parameters("rough", theta=19.5)


# --- Haff (section 3) -------------------------------------------------------------------------
def test_smooth_plane_theta0_and_cases(smooth):
    sol = analytic.haff(smooth)
    assert round(sol["theta0_deg"], 2) == 15.49
    assert sol["case"] == 1 and sol["case2_range_deg"] is None
    assert sol["L"] / sol["M"] > sol["l"] / sol["m"]
    assert analytic.haff(smooth.replace(theta=15.5))["case"] is None
    assert analytic.haff(smooth.replace(theta=15.5))["depth"] is None


def test_smooth_plane_depth_at_15_deg(smooth):
    # root of I1/I0 = (m tan^2 - l)/sqrt(L - M tan^2) = 0.85284 at zeta = W h/d
    depth = analytic.haff(smooth)["depth"]
    assert round(depth, 2) == 17.10                        # docs/model.md §9


def test_rough_plane_case2_range(rough):
    sol = analytic.haff(rough)
    low, high = sol["case2_range_deg"]
    assert (round(low, 2), round(high, 2)) == (18.39, 19.98)
    assert sol["case"] == 2 and sol["theta0_deg"] is None
    assert 0.0 < sol["depth"] < math.inf
    assert analytic.haff(rough.replace(theta=18.3))["case"] is None
    assert analytic.haff(rough.replace(theta=20.0))["case"] is None


def test_depth_curves_are_monotone(smooth, rough):
    case1 = analytic.haff_depth_curve(smooth, [7.0, 8.0, 10.0, 12.0, 14.0, 15.0, 15.4, 15.5])
    assert np.isnan(case1[0]) and np.isnan(case1[-1])
    assert np.all(np.diff(case1[1:-1]) > 0.0)             # figure 3: h grows towards theta0
    case2 = analytic.haff_depth_curve(rough, [18.3, 18.4, 19.0, 19.5, 19.9, 20.0])
    assert np.isnan(case2[0]) and np.isnan(case2[-1])
    assert np.all(np.diff(case2[1:-1]) < 0.0)             # figure 5: h grows as theta falls


def test_velocity_profile_slip_and_shear(smooth):
    h = analytic.haff(smooth)["depth"]
    u = analytic.haff_velocity(smooth, 0.5, [0.0, h / 2, h])
    assert np.all(np.diff(u) < 0.0)                       # z points down from the surface
    assert analytic.haff_velocity(smooth, 1.0, h) == pytest.approx(2.0 * u[-1])  # u ~ A


@pytest.mark.parametrize("plane", ["smooth", "rough"])
def test_mass_flow_two_solutions(plane, smooth, rough):
    params = smooth if plane == "smooth" else rough
    a_max, mdot_max = analytic.haff_max_mass_flow(params)
    assert analytic.haff_mass_flow(params, 1e-6 * a_max) < 1e-5 * mdot_max   # ~ A
    assert analytic.haff_mass_flow(params, 1e3 * a_max) < 1e-12 * mdot_max   # ~ A^-5
    target = 0.4 * mdot_max
    slow, fast = analytic.haff_solutions(params, target)
    assert slow < a_max < fast
    for a in (slow, fast):
        assert analytic.haff_mass_flow(params, a) == pytest.approx(target, rel=1e-9)
    with pytest.raises(ValueError, match="outside"):
        analytic.haff_solutions(params, 1.01 * mdot_max)


def test_mass_flow_needs_a_solution(smooth):
    with pytest.raises(ValueError, match="no solution"):
        analytic.haff_mass_flow(smooth.replace(theta=15.5), 0.5)
    with pytest.raises(ValueError, match="positive"):
        analytic.haff_mass_flow(smooth, 0.0)


# --- locked flow (Appendix) -------------------------------------------------------------------
def test_table3_explicit_from_a22(smooth):
    """Full precision from (A22): nu = 0.56566 prints as 0.566, the rest within 0.6 %."""
    sol = analytic.locked_flow(smooth, 9.89)
    assert round(sol["nu_mean"], 3) == 0.566
    for key, (value, _) in TABLE3_EXPLICIT.items():
        assert sol[key] == pytest.approx(value, rel=6e-3), key


def test_table3_explicit_digits(smooth):
    """Table 3's explicit column to the printed digits, carrying nu = 0.566 as the table does.

    u_L* = 0.44442 here; the printed 0.4445 is u_L* - u_sl* of (A19) added to the printed
    u_sl* = 0.4236 (and mdot* = 3.980 follows from either, not from nu u_L* = 0.566 x 0.4445).
    """
    nu = round(analytic.locked_flow(smooth, 9.89)["nu_mean"], 3)
    sol = analytic.locked_flow(smooth, 9.89, nu=nu)
    for key in ("nu_mean", "T_base", "u_slip", "Y_L", "mdot"):
        value, digits = TABLE3_EXPLICIT[key]
        assert round(sol[key], digits) == value, key
    assert round(sol["u_surface"], 4) == 0.4444
    rise = sol["u_surface"] - sol["u_slip"]
    assert round(round(sol["u_slip"], 4) + rise, 4) == TABLE3_EXPLICIT["u_surface"][0]


def test_printed_surface_exponent_fits_worse(smooth):
    """docs/model.md §4: k = 3/2 (the OCR) fits Table 3 worse than k = 2/3 (here the explicit
    column: worse on nu, u_sl*, u_L*, mdot* and in the worst entry; T0* is 0.32 % vs 0.36 %)."""
    def errors(params):
        sol = analytic.locked_flow(params, 9.89)
        return {key: abs(sol[key] / value - 1) for key, (value, _) in TABLE3_EXPLICIT.items()}
    printed, checked = errors(smooth.replace(k_surface=1.5)), errors(smooth)
    assert all(printed[key] > checked[key] for key in ("nu_mean", "u_slip", "u_surface", "mdot"))
    assert max(printed.values()) > max(checked.values())
    assert round(analytic.locked_flow(smooth.replace(k_surface=1.5), 9.89)["nu_mean"], 3) != 0.566


def test_locked_temperature_profiles(smooth):
    sol = analytic.locked_flow(smooth, 9.89)
    Y = np.linspace(0.0, 1.0, 11)
    a11, a13 = analytic.locked_temperature(sol, Y)
    assert a11[0] == a13[0] == sol["T_base"]
    assert np.allclose(a11[:6], a13[:6], rtol=2e-3)         # (A13) holds in the lower half
    assert a11[-1] > a13[-1]                                 # zero flux at Y = 1 (A4)
    T_L = sol["T_base"] * math.exp(-2.0 * sol["lambda"] * sol["Y_L"] / 3.0)
    assert analytic.locked_temperature(sol, sol["Y_L"])[1] == pytest.approx(T_L)


@pytest.mark.parametrize("overrides, depth, message", [
    ({"theta": 30.0}, 9.89, "sin\\(phi\\)"),                # tan(theta) >= sin(phi)
    ({"theta": 10.0}, 9.89, "T0\\*"),                       # tan(theta) < tan(delta)
    ({"p_f": 0.0}, 9.89, "frictional stress"),
    ({}, 2.0, "successive substitution for Y_L"),           # thick shear layer: diverges
    ({}, -1.0, "positive"),
])
def test_locked_flow_errors(smooth, overrides, depth, message):
    with pytest.raises(ValueError, match=message):
        analytic.locked_flow(smooth.replace(**overrides), depth)


def test_locked_flow_rejects_nu_outside_range(smooth):
    with pytest.raises(ValueError, match="outside"):
        analytic.locked_flow(smooth, 9.89, nu=0.7)
