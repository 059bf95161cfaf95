"""Property-based tests (hypothesis): parameter validation and the closures of docs/model.md §2.

- Validation: every field of :class:`Parameters` accepts values inside its documented range and
  rejects values outside it (and non-finite ones) with a ParameterError naming the field;
  ``make_parameters`` does the same for its overrides, plane, theory and units.
- Closures, for 0 < nu < nu0: g0 > 1 and f1, f2, f3, f5 (e < 1), the wall coefficient and
  f6, f7, f8 positive; the normal stress f1 T + N_f increasing in nu at fixed T (so the normal
  balance (A1) has one nu for each T and load); the Table-2 dense limits
  (ClosureSet.dense_limit) approach the full closures as nu -> nu0, with a relative error that
  shrinks toward nu0 and is O(1/g0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON as paper
from granflow_fem.core.parameters import Parameters, make_parameters
from granflow_fem.core.errors import ParameterError

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)

# field -> (lower, upper, lower included, upper included); None = unbounded
RANGES = {
    "e": (0.0, 1.0, False, True),
    "e_w": (0.0, 1.0, False, True),
    "nu0": (0.0, 0.74, False, True),
    "theta": (0.0, 90.0, False, False),
    "phi": (0.0, 90.0, True, False),
    "delta": (0.0, 90.0, True, False),
    "specularity": (0.0, 1.0, True, True),
    "rho_p": (0.0, None, False, None),
    "d": (0.0, None, False, None),
    "Fr": (0.0, None, True, None),
    "p": (1.0, None, True, None),
    "n": (0.0, None, False, None),
    "g": (0.0, None, False, None),
    "p_f": (0.0, 1.0, True, True),
    "k_surface": (0.0, None, False, None),
    "eps": (0.0, None, False, None),
}


def inside(name: str):
    lo, hi, lo_in, hi_in = RANGES[name]
    top = 1e6 if hi is None else hi
    return st.floats(lo, top, exclude_min=not lo_in, exclude_max=not hi_in, allow_nan=False)


def companions(name: str) -> dict:
    """Other fields that must move with ``name`` (nu_min < nu0 ties them)."""
    return {"nu_min": 0.0} if name == "nu0" else {}


def outside(name: str):
    lo, hi, lo_in, hi_in = RANGES[name]
    below = st.floats(max_value=lo, exclude_max=lo_in, allow_nan=False, allow_infinity=False,
                      min_value=-1e6)
    if hi is None:
        return below
    above = st.floats(min_value=hi, exclude_min=hi_in, max_value=1e6, allow_nan=False)
    return below | above


@pytest.mark.parametrize("name", sorted(RANGES))
@SETTINGS
@given(data=st.data())
def test_parameter_ranges(name, data):
    good = data.draw(inside(name), label=name)
    Parameters(**{name: good}, **companions(name))   # no error inside the range
    bad = data.draw(outside(name) | st.sampled_from([math.nan, math.inf, -math.inf]),
                    label=f"bad {name}")
    with pytest.raises(ParameterError, match=rf"^{name} = "):
        Parameters(**{name: bad}, **companions(name))


@SETTINGS
@given(nu0=st.floats(0.3, 0.74), frac=st.floats(0.0, 1.0, exclude_max=True),
       above=st.floats(0.0, 1.0))
def test_nu_min_relative_to_nu0(nu0, frac, above):
    Parameters(nu0=nu0, nu_min=frac * nu0)
    with pytest.raises(ParameterError, match=r"^nu_min = "):
        Parameters(nu0=nu0, nu_min=nu0 * (1.0 + above))


@SETTINGS
@given(plane=st.sampled_from(["smooth", "rough"]),
       theory=st.sampled_from([None, "collisional", "frictional-collisional"]),
       name=st.sampled_from(sorted(RANGES)), data=st.data())
def test_make_parameters_overrides(plane, theory, name, data):
    good = data.draw(inside(name), label=name)
    p = make_parameters(plane, theory, **{name: good}, **companions(name))
    assert getattr(p, name) == good
    if theory is not None and name != "p_f":
        assert p.p_f == {"collisional": 0.0, "frictional-collisional": 1.0}[theory]
    bad = data.draw(outside(name), label=f"bad {name}")
    with pytest.raises(ParameterError, match=rf"^{name} = "):
        make_parameters(plane, theory, **{name: bad}, **companions(name))


@SETTINGS
@given(word=st.text(min_size=1, max_size=12))
def test_make_parameters_names(word):
    if word not in ("smooth", "rough"):
        with pytest.raises(ParameterError, match="plane"):
            make_parameters(word)
    if word not in ("collisional", "frictional-collisional"):
        with pytest.raises(ParameterError, match="theory"):
            make_parameters("smooth", word)
    if word not in ("cgs", "si"):
        with pytest.raises(ParameterError, match="units"):
            make_parameters("smooth", units=word)
    # the parameter fields and their command-line names, and make_parameters' own arguments (a
    # word drawn as "theory" is passed as the theory, not as an override)
    known = set(RANGES) | {"nu_min", "pf", "plane", "theory", "units", "friction"}
    if word not in known:
        with pytest.raises(ParameterError, match="unknown parameter"):
            make_parameters("smooth", **{word: 1.0})


@SETTINGS
@given(value=st.floats(1e-3, 1e3))
def test_si_input_is_the_cgs_value(value):
    for name, factor in (("rho_p", 1e-3), ("d", 1e2), ("Fr", 10.0), ("g", 1e2)):
        si = make_parameters("smooth", units="si", **{name: value})
        assert getattr(si, name) == pytest.approx(value * factor, rel=1e-14)


# --- closures --------------------------------------------------------------------------------
nu0s = st.floats(0.4, 0.74)
fractions = st.floats(1e-6, 1.0 - 1e-6)        # nu / nu0
restitution = st.floats(0.0, 1.0, exclude_max=True)


@SETTINGS
@given(nu0=nu0s, frac=fractions, e=restitution)
def test_closures_positive(nu0, frac, e):
    nu = frac * nu0
    assert paper.g0(nu, nu0) > 1.0
    values = {"f1": paper.f1(nu, nu0), "f2": paper.f2(nu, nu0), "f3": paper.f3(nu, nu0),
              "f5": paper.f5(nu, nu0, e), "wall": paper.wall_coefficient(nu, nu0),
              "f6": paper.f6(nu, nu0), "f7": paper.f7(nu, nu0), "f8": paper.f8(nu, nu0),
              "mu_b": paper.bulk_viscosity(nu, nu0)}
    for name, v in values.items():
        assert math.isfinite(v) and v > 0.0, (name, nu, nu0, v)


@SETTINGS
@given(nu0=nu0s, frac=fractions, e=st.floats(0.0, 1.0))
def test_closures_numpy_vectorized(nu0, frac, e):
    """The numpy path gives the scalar values elementwise (one code for scalars and arrays)."""
    nus = np.array([0.5, 1.0]) * frac * nu0
    for f in (paper.f1, paper.f2, paper.f3, paper.g0):
        arr = f(nus, nu0)
        assert arr == pytest.approx([f(float(x), nu0) for x in nus], rel=1e-14)
    assert paper.f5(nus, nu0, e) == pytest.approx([paper.f5(float(x), nu0, e) for x in nus], rel=1e-14,
                                               abs=1e-300)


@SETTINGS
@given(nu0=nu0s, frac_min=st.floats(0.0, 0.95), T=st.floats(1e-6, 1e3),
       p_f=st.floats(0.0, 1.0), theta=st.floats(1.0, 60.0), Fr_star=st.floats(0.0, 1e-1),
       a=fractions, b=fractions)
def test_normal_stress_increasing_in_nu(nu0, frac_min, T, p_f, theta, Fr_star, a, b):
    """f1(nu) T + N_f(nu) is strictly increasing in nu on (0, nu0) at fixed T* > 0."""
    lo, hi = sorted((a, b))
    if hi - lo < 1e-9:
        return
    nu_min, cos_t = frac_min * nu0, math.cos(math.radians(theta))

    def sigma(frac):
        nu = frac * nu0
        return paper.f1(nu, nu0) * T + paper.frictional_normal_stress(nu, nu0, nu_min, Fr_star, 2.0,
                                                                5.0, cos_t, p_f)
    assert sigma(hi) > sigma(lo)
    # and on a fine grid across the whole interval (the monotonicity is not just pairwise luck)
    grid = np.linspace(lo, hi, 64) * nu0
    values = paper.f1(grid, nu0) * T + paper.frictional_normal_stress(grid, nu0, nu_min, Fr_star, 2.0,
                                                                5.0, cos_t, p_f)
    assert np.all(np.diff(values) > 0.0)


@SETTINGS
@given(nu0=nu0s, e=restitution, k=st.integers(1, 5), frac=st.floats(0.9, 0.999))
def test_dense_limit_table2(nu0, e, k, frac):
    """Table 2 (g0 >> 1): f_i^dense / f_i -> 1 as nu -> nu0 with an error O(1/g0).

    frac = nu/nu0 and frac' = 1 - (1 - frac)/10^k, 10 to 1e5 times closer to nu0 (g0 grows by
    about that factor): the relative error of f1, f2, f3, f6, f7, f8 is below 2/g0 at both, and it
    falls at least like 1/g0 (within 50 %).  f5 is the same function in both (nu^2 g0 exactly).
    """
    closer = 1.0 - (1.0 - frac) / 10.0**k
    full = {name: getattr(paper, name) for name in ("f1", "f2", "f3", "f6", "f7", "f8")}

    def rel_errors(fr):
        nu = fr * nu0
        dense = paper.dense_limit(nu, nu0, e)
        assert dense["f5"] == paper.f5(nu, nu0, e)
        return {name: abs(dense[name] / f(nu, nu0) - 1.0) for name, f in full.items()}, \
            paper.g0(nu, nu0)

    far, g_far = rel_errors(frac)
    near, g_near = rel_errors(closer)
    assert g_near > g_far
    for name in full:
        assert 0.0 < far[name] <= 2.0 / g_far, (name, far[name], g_far)
        assert near[name] <= 2.0 / g_near, (name, near[name], g_near)
        assert near[name] <= far[name], (name, far[name], near[name])
        assert near[name] <= 1.5 * far[name] * g_far / g_near, (name, far[name], near[name])


def test_dense_limit_at_table3_nu():
    """At the Table 3 block (nu = 0.566, g0 = 22) the Table-2 forms of f1..f3 are within 4 %."""
    nu, nu0 = 0.566, 0.65
    dense = paper.dense_limit(nu, nu0, 0.91)
    for name, f in {"f1": paper.f1, "f2": paper.f2, "f3": paper.f3}.items():
        assert dense[name] == pytest.approx(f(nu, nu0), rel=0.04), name


# --- steady solver smoke (the cheap end of benchmarks/stress.py) ----------------------------
def test_specularity_zero_needs_the_regularized_wall_law():
    """phi' = 0: no collisional wall drag, so the inverse wall law cannot give the slip; the
    model refuses it by name; the regularized law takes it."""
    from granflow_fem.chute.steady import SteadyStates
    from granflow_fem.discretize.model import Discretization

    with pytest.raises(ParameterError, match="specularity = 0.*--friction regularized"):
        SteadyStates(make_parameters("smooth", specularity=0.0), Discretization(cells=40))
    chute = SteadyStates(make_parameters("smooth", specularity=0.0, friction="regularized"),
                  Discretization(cells=40))
    assert not chute.model.inverse



@settings(max_examples=4, deadline=None, derandomize=True)
@given(plane=st.sampled_from(["smooth", "rough"]), theta=st.floats(5.0, 30.0),
       e=st.floats(0.5, 0.99), e_w=st.floats(0.5, 0.99),
       specularity=st.floats(0.0, 1.0, exclude_min=True),    # 0: see the test below
       p_f=st.floats(0.0, 1.0), log_depth=st.floats(math.log(0.5), math.log(10.0)))
@example(plane="smooth", theta=15.0, e=0.91, e_w=0.91, specularity=0.25, p_f=1.0,
         log_depth=math.log(3.0))                      # Table 1 values: converges
@example(plane="rough", theta=19.5, e=0.91, e_w=0.8, specularity=0.85, p_f=0.0,
         log_depth=math.log(5.0))
def test_steady_solve_converges_or_fails_cleanly(plane, theta, e, e_w, specularity, p_f,
                                                  log_depth):
    """Any parameters in range: a steady state with a small residual and finite outputs, or a
    one-line NoSteadyState/ConvergenceError -- never another exception or a NaN."""
    from granflow_fem.chute.steady import SteadyStates
    from granflow_fem.core.errors import NoSteadyState
    from granflow_fem.discretize.model import Discretization
    from granflow_fem.core.errors import ConvergenceError

    params = make_parameters(plane, theta=theta, e=e, e_w=e_w, specularity=specularity,
                             p_f=p_f)
    depth = math.exp(log_depth)
    chute = SteadyStates(params, Discretization(cells=40))
    try:
        sol = chute.solve("depth", depth)
    except (NoSteadyState, ConvergenceError) as err:
        assert str(err) and "\n" not in str(err)
        table1 = (plane, theta, p_f) == ("smooth", 15.0, 1.0)
        assert not table1, f"the Table 1 example must converge: {err}"
        return
    # the Newton correction of [F; G] with the depth fixed, relative to the state: converged
    system, _ = chute.system("depth")
    system.arclength[:] = 0.0
    system.arclength[-1], system.arclength_rhs = 1.0, depth
    X = system.get()
    r = system.residual(X)
    system.jacobian(X)
    assert np.max(np.abs(system.solve_linear(r))) < 1e-8 * max(1.0, np.max(np.abs(X)))
    assert sol.values["depth"] == pytest.approx(depth, rel=1e-9)
    assert all(math.isfinite(v) for v in sol.values.values() if isinstance(v, float))
