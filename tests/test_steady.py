"""Steady states against the paper: Table 3, mesh convergence, conservation and an independent
numpy check of the steady equations (A1)-(A6) on the profiles (docs/model.md §4, §7, §9).

The profiles are nodal values, on sorted dof coordinates in the mass coordinate xi, of the P2
state (z, u~, s) with nu = nu0/(1 + exp(-z)) and T* = exp(s).  Each cell therefore contributes
three consecutive nodes [x_i, x_mid, x_i+1], and the FE state is rebuilt exactly from them by
quadratic interpolation of z, u~ and s.  The change of variables to the paper's Y = y/h is
dY/dxi = H / (A nu), A = h/d, H the hold-up.
"""

import math

import numpy as np
import pytest
from conftest import rel

from granflow_fem.physics.closures import LUN_JOHNSON_JACKSON as paper
from granflow_fem.discretize.model import Discretization

TABLE3_DEPTH = 9.89                      # h/d of Table 3 (also in conftest.py)

# Table 3, numerical column (smooth plane, 15 deg, frictional-collisional, h/d = 9.89)
TABLE3_NUMERICAL = {"nu_mean": 0.567, "T_base": 0.1192, "u_slip": 0.4256, "u_surface": 0.4601,
                    "mdot": 4.058}


# --- numpy helpers on the nodal profiles ---------------------------------------------------------
def cells_of(f):
    """(left, mid, right) nodal values of every P2 cell."""
    return f[0:-1:2], f[1::2], f[2::2]


def p2_values(f, t):
    """Quadratic interpolant of every cell at reference points t in [0, 1] (shape cells x t)."""
    a, m, b = (c[:, None] for c in cells_of(f))
    return a * 2 * (t - 0.5) * (t - 1) - m * 4 * t * (t - 1) + b * 2 * t * (t - 0.5)


def p2_slopes(f, t, h):
    """d/dxi of the quadratic interpolant of every cell at reference points t."""
    a, m, b = (c[:, None] for c in cells_of(f))
    return (a * (4 * t - 3) + m * (4 - 8 * t) + b * (4 * t - 1)) / h[:, None]


def three_point_weights(t, upper=1.0):
    """Weights of the nodes (0, t, 1) for the exact integral over [0, upper] of the quadratic
    through them (t may be an array: one cell each)."""
    def integral(c2, c1, c0):     # int_0^upper c2 x^2 + c1 x + c0
        return c2 * upper**3 / 3 + c1 * upper**2 / 2 + c0 * upper
    w0 = integral(1 / t, -(1 + t) / t, 1.0)                    # (x - t)(x - 1)/t
    wm = integral(1 / (t * (t - 1)), -1 / (t * (t - 1)), 0.0)  # x (x - 1)/(t (t - 1))
    w1 = integral(1 / (1 - t), -t / (1 - t), 0.0)              # x (x - t)/(1 - t)
    return w0, wm, w1


def depth_coordinate(xi, nu, H):
    """y~ at every node, y~ = H int_0^xi dxi'/nu, integrating the quadratic through the nodal
    1/nu of each cell exactly (Simpson on full cells)."""
    g0_, gm, g1 = cells_of(1.0 / nu)
    h = np.diff(xi[::2])
    y = np.zeros_like(xi)
    y[2::2] = H * np.cumsum(h / 6 * (g0_ + 4 * gm + g1))
    y[1::2] = y[0:-1:2] + H * h / 24 * (5 * g0_ + 8 * gm - g1)
    return y


def cumulative_in_y(y, f):
    """int_0^y f dy' at every node, cell-wise quadratic in y through the three nodes."""
    y0, ym, y1 = cells_of(y)
    f0, fm, f1 = cells_of(f)
    length, t = y1 - y0, (ym - y0) / (y1 - y0)
    w = three_point_weights(t)
    half = three_point_weights(t, upper=t)
    out = np.zeros_like(y)
    out[2::2] = np.cumsum(length * (w[0] * f0 + w[1] * fm + w[2] * f1))
    out[1::2] = out[0:-1:2] + length * (half[0] * f0 + half[1] * fm + half[2] * f1)
    return out


class Reconstruction:
    """The steady state of a Steady result in the paper's variables, from the profiles alone."""

    def __init__(self, st, points=8):
        p, prof, v = st.params, st.profiles, st.values
        self.p, self.nu0 = p, p.nu0
        self.A, self.H, self.B = v["depth"], v["holdup"], p.B
        self.cos_t = math.cos(math.radians(p.theta))
        self.xi, self.nu, self.T, self.u = prof["xi"], prof["nu"], prof["T"], prof["u"]
        self.us = self.u / math.sqrt(self.A * self.B)           # u* = u~/sqrt(A B)
        self.h = np.diff(self.xi[::2])
        gp, gw = np.polynomial.legendre.leggauss(points)
        self.t, w = 0.5 * (gp + 1), 0.5 * gw
        self.w = w                                              # Gauss weights on [0, 1]
        z, s = np.log(self.nu / (self.nu0 - self.nu)), np.log(self.T)
        self.s = s
        self.nu_q = self.nu0 / (1 + np.exp(-p2_values(z, self.t)))
        self.T_q = np.exp(p2_values(s, self.t))
        self.xi_q = self.xi[0:-1:2, None] + self.h[:, None] * self.t
        dxi_dY = self.A * self.nu_q / self.H
        self.dus_dY_q = p2_slopes(self.us, self.t, self.h) * dxi_dY
        self.dY_q = self.h[:, None] * w / dxi_dY               # quadrature weights in Y
        self.W = paper.surface_load(self.nu[-1], self.nu0, p.k_surface)

    def Nf(self, nu):
        p = self.p
        return paper.frictional_normal_stress(nu, self.nu0, p.nu_min, p.Fr_star, p.p, p.n,
                                           self.cos_t, p.p_f)

    def dT_dY_end(self, end):
        """dT*/dY at Y = 0 (end=0) or Y = 1 (end=-1) from the P2 interpolant of s = log T*."""
        s, i = self.s, end
        if end == 0:
            ds = (-3 * s[0] + 4 * s[1] - s[2]) / self.h[0]
        else:
            ds = (s[-3] - 4 * s[-2] + 3 * s[-1]) / self.h[-1]
        return self.T[i] * ds * self.A * self.nu[i] / self.H


@pytest.fixture(scope="module")
def rec(table3):
    return Reconstruction(table3)



# --- (a) Table 3 --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(TABLE3_NUMERICAL))
def test_table3_numerical_column(table3, name):
    assert table3.values["depth"] == pytest.approx(TABLE3_DEPTH, rel=1e-10)
    assert rel(table3.values[name], TABLE3_NUMERICAL[name]) < 0.02


def test_table3_shear_layer_thickness(table3):
    # Y_L ~ 0.07: where u* has made 90 % of its rise from u_sl* to u_L* (docs/model.md §9)
    prof = table3.profiles
    us, Y = prof["u_star"], prof["y_over_h"]
    assert np.all(np.diff(us) >= 0.0)                         # u* rises monotonically
    frac = (us - us[0]) / (us[-1] - us[0])
    assert 0.06 < np.interp(0.9, frac, Y) < 0.08


# --- (b) mesh convergence -----------------------------------------------------------------------
def test_mesh_convergence(table3, table3_fine):
    assert table3.disc.cells == Discretization().cells
    assert table3_fine.disc.cells == 2 * Discretization().cells
    coarse, fine = table3.values, table3_fine.values
    assert rel(coarse["mdot"], fine["mdot"]) < 1e-6
    for name in ("holdup", "T_base", "u_slip", "u_surface", "nu_mean", "nu_surface"):
        assert rel(coarse[name], fine[name]) < 1e-6, name


# --- (c) conservation ---------------------------------------------------------------------------
def test_holdup_and_depth_from_profiles(table3):
    v, prof = table3.values, table3.profiles
    xi, nu = prof["xi"], prof["nu"]
    # nodes are cells [x_i, x_mid, x_i+1] with the midpoint exactly in the middle
    assert len(xi) == 2 * table3.disc.cells + 1
    assert np.allclose(xi[1::2], 0.5 * (xi[0:-1:2] + xi[2::2]), rtol=0, atol=1e-14)
    A, H = v["depth"], v["holdup"]
    # A = H int_0^1 dxi/nu (Simpson per cell)
    y = depth_coordinate(xi, nu, H)
    assert rel(y[-1], A) < 1e-9
    # H = A int_0^1 nu d(y/h), integrated in y (cell-wise quadratic in y)
    H_y = A * cumulative_in_y(y / y[-1], nu)[-1]
    assert rel(H_y, H) < 1e-9
    assert rel(H_y / y[-1], v["nu_mean"]) < 1e-9
    # the profiles' own y (trapezoid) agrees to O(h^2)
    assert rel(prof["y"][-1], A) < 1e-6
    assert np.max(np.abs(prof["y_over_h"] - y / y[-1])) < 1e-6


# --- (d) the steady equations (A1)-(A6) -----------------------------------------------------------
def test_A1_normal_stress_pointwise(rec):
    y = depth_coordinate(rec.xi, rec.nu, rec.H)
    weight_above = cumulative_in_y(y, rec.nu)
    weight_above = weight_above[-1] - weight_above                 # A int_Y^1 nu dY
    lhs = paper.f1(rec.nu, rec.nu0) * rec.T + rec.Nf(rec.nu)
    rhs = weight_above + rec.W
    assert np.max(np.abs(lhs - rhs) / rhs) < 2e-5
    assert np.max(rec.Nf(rec.nu)) > 1.0                              # friction carries load here


def test_A2_coulomb_locking(rec):
    """f2/sqrt(AB) sqrt(T*) du*/dY = max(0, N - (sin phi/B) N_f), the exact locking form.

    The inverse friction law holds it in the weak form of the finite elements (the moments of
    every cell against its discontinuous P1 functions) to the solver's precision; pointwise it is
    met to the discretization error in shearing cells (measured 3.2e-6 at worst, in the cell
    where the yield stress is crossed inside the cell) and to 4e-9 in the locked block."""
    N = rec.H * (1 - rec.xi_q) + rec.W
    lhs = paper.f2(rec.nu_q, rec.nu0) / math.sqrt(rec.A * rec.B) * np.sqrt(rec.T_q) * rec.dus_dY_q
    rhs = np.maximum(0.0, N - math.sin(math.radians(rec.p.phi)) / rec.B * rec.Nf(rec.nu_q))
    err = (lhs - rhs) / N.max()
    moments = [np.abs((err * rec.w).sum(axis=1)).max(),
               np.abs((err * rec.w * (rec.t - 0.5)).sum(axis=1)).max()]
    assert max(moments) < 1e-8, moments
    locked = rhs == 0.0
    assert np.abs(err[locked]).max() < 1e-8
    assert np.abs(err).max() < 1e-5
    assert 0.5 < locked.mean() < 0.95                     # a dense locked block above a shear layer
    assert np.all(rec.xi_q[locked] > 0.05)


def test_A5_wall_shear_balance(rec):
    p, nu0, nu, T = rec.p, rec.nu0, rec.nu[0], rec.T[0]
    lhs = (math.sqrt(rec.A / rec.B) * p.D * paper.f2(nu, nu0) * paper.f8(nu, nu0) * math.sqrt(T)
           * rec.us[0] + math.tan(math.radians(p.delta)) / rec.B * rec.Nf(nu))
    rhs = rec.H + rec.W                                            # A int_0^1 nu dY + W
    assert rel(lhs, rhs) < 1e-6
    assert rec.us[0] > 0                                           # the wall slips


def test_free_surface(rec, table3):
    # normal stress = weight of the top layer, zero pseudo-thermal flux, nu(1) = nu_s
    normal = paper.f1(rec.nu[-1], rec.nu0) * rec.T[-1] + rec.Nf(rec.nu[-1])
    assert rel(normal, rec.W) < 2e-5
    assert abs(rec.dT_dY_end(-1)) < 1e-5 * abs(rec.dT_dY_end(0))
    assert rec.nu[-1] == table3.values["nu_surface"]


def test_A6_base_energy_flux(rec):
    p, nu0, nu = rec.p, rec.nu0, rec.nu[0]
    bc = rec.A * p.C * paper.f6(nu, nu0) * rec.T[0] - rec.A**2 * rec.B * p.D * paper.f7(nu, nu0) * rec.us[0]**2
    assert bc < 0                                     # the slipping smooth wall heats the layer
    assert rel(rec.dT_dY_end(0), bc) < 5e-5


def _energy_terms(rec, production, dissipation):
    p, nu0, nu, T = rec.p, rec.nu0, rec.nu[0], rec.T[0]
    dTdY0 = rec.A * p.C * paper.f6(nu, nu0) * T - rec.A**2 * rec.B * p.D * paper.f7(nu, nu0) * rec.us[0]**2
    wall = paper.f3(nu, nu0) * math.sqrt(T) * dTdY0           # f3 sqrt(T*) dT*/dY at Y = 0, by (A6)
    return wall, production - dissipation


def test_A3_global_energy_balance(rec):
    """int_0^1 (A3) dY with dT*/dY(1) = 0 and (A6):
    f3 sqrt(T*) dT*/dY |_0 = A B int f2 sqrt(T*) (du*/dY)^2 dY - A^2 int f5 T*^(3/2) dY."""
    prod = rec.A * rec.B * np.sum(paper.f2(rec.nu_q, rec.nu0) * np.sqrt(rec.T_q) * rec.dus_dY_q**2
                                  * rec.dY_q)
    diss = rec.A**2 * np.sum(paper.f5(rec.nu_q, rec.nu0, rec.p.e) * rec.T_q**1.5 * rec.dY_q)
    wall, net = _energy_terms(rec, prod, diss)
    assert 0 < prod < diss                           # dissipation exceeds shear work ...
    assert abs(wall - net) < 1e-8 * diss             # ... by what the wall supplies


def test_A3_global_energy_balance_nodal(rec, table3):
    """The same balance with only the printed profiles (y/h, u*, T*, nu), np.gradient and the
    trapezoid rule: a cruder check of the profiles a user gets."""
    prof = table3.profiles
    Y, us, nu, T = prof["y_over_h"], prof["u_star"], prof["nu"], prof["T"]
    prod = rec.A * rec.B * np.trapezoid(paper.f2(nu, rec.nu0) * np.sqrt(T) * np.gradient(us, Y)**2, Y)
    diss = rec.A**2 * np.trapezoid(paper.f5(nu, rec.nu0, rec.p.e) * T**1.5, Y)
    wall, net = _energy_terms(rec, prod, diss)
    assert abs(wall - net) < 1e-3 * diss


# --- (e) collisional = frictional-collisional where nu < nu_min ---------------------------------
@pytest.mark.parametrize("depth", [3.0, 6.0])
def test_collisional_coincides_in_thin_layers(steady, depth):
    coll = steady("collisional", "depth", depth)
    fric = steady("frictional-collisional", "depth", depth)
    assert fric.profiles["nu"].max() < fric.params.nu_min          # no friction anywhere
    for name in ("mdot", "holdup", "T_base", "u_slip", "u_surface"):
        assert rel(coll.values[name], fric.values[name]) < 1e-3, name


def test_collisional_departs_in_dense_layers(steady, table3):
    # control: once nu exceeds nu_min the theories differ (paper Fig 9)
    coll = steady("collisional", "depth", TABLE3_DEPTH)
    fric = table3
    assert fric.profiles["nu"].max() > fric.params.nu_min
    assert rel(coll.values["mdot"], fric.values["mdot"]) > 0.5


# --- (f) the hold-up as the parameter -------------------------------------------------------------
def test_holdup_solve_returns_table3_depth(steady, table3):
    H, mdot = table3.values["holdup"], table3.values["mdot"]
    sol = steady("frictional-collisional", "H", H, near_mdot=mdot)
    assert sol.values["holdup"] == pytest.approx(H, rel=1e-12)
    assert rel(sol.values["depth"], TABLE3_DEPTH) < 1e-6
    assert rel(sol.values["mdot"], mdot) < 1e-6
    picked = sol.candidates[sol.index]
    assert all(abs(picked["mdot"] - mdot) <= abs(c["mdot"] - mdot) for c in sol.candidates)


def test_one_vocabulary_for_the_hold_up(table3) -> None:
    """The Python API takes "holdup" as the command line and the CSV/JSON keys do, and its
    results carry mdot*, the hold-up and the depth as attributes: SteadyStates.solve's Solution and
    Transient.run's result."""
    from granflow_fem.chute.steady import SteadyStates
    from granflow_fem.chute.transient import Transient

    chute = SteadyStates(table3.params, table3.disc)
    sol = chute.solve("holdup", table3.values["holdup"])
    assert (sol.mdot, sol.holdup, sol.depth) == (sol.values["mdot"], sol.values["holdup"],
                                                 sol.values["depth"])
    assert rel(sol.mdot, table3.values["mdot"]) < 1e-9
    run = Transient(chute.model).run(t_final=1.0, until_steady=False)
    assert run.mdot == pytest.approx(sol.mdot, rel=1e-9) and run.holdup == sol.holdup
