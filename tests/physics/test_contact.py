"""Polach contact, paper eqs (20)-(23): closed forms, symmetries, the adhesion peak and the published sets.

The reference curve ``_polach_reference`` is written here from the printed equations, independently of
``railgym.physics.contact``; peaks are found here by a dense grid plus scipy's bounded Brent search.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from railgym.physics.contact import (
    CONDITIONS,
    CONDITIONS_POLACH2005,
    ContactParams,
    PolachCondition,
    creepage,
    peak,
    peak_kernel,
    polach_force,
)

F_N, G, A, B, C11 = 60e3, 8.4e10, 1.5e-3, 7.5e-3, 4.12  # the paper's contact values
NAMES = tuple(CONDITIONS)


def _polach_reference(xi, v, cond: PolachCondition, with_pi: bool = False, v_reg: float = 0.1):
    """Eqs (20)-(22) as printed, with the creepage regularisation documented in contact.py (V -> max(|V|, v_reg))."""
    xi = np.asarray(xi, dtype=float)
    v_ref = np.maximum(np.abs(v), v_reg)
    mu = cond.mu_0 * ((1.0 - cond.d) * np.exp(-cond.b * np.abs(xi) * v_ref) + cond.d)  # (21)
    eps = G * A * B * C11 / (4.0 * F_N * mu) * xi * (math.pi if with_pi else 1.0)  # (22)
    return 2.0 * F_N * mu / math.pi * (cond.k_a * eps / (1.0 + (cond.k_a * eps) ** 2) + np.arctan(cond.k_s * eps))


def _reference_peak(cond: PolachCondition, v: float, xi_max: float = 1.0) -> tuple[float, float]:
    """The first local maximum on a dense linear grid (1e-5 resolution) of (0, xi_max], refined by Brent.

    The first, not the global one: past the peak the curve falls and then rises again towards D mu_0 F_N.
    """
    grid = np.linspace(1e-6, xi_max, int(xi_max * 1e5) + 1)
    f = _polach_reference(grid, v, cond)
    down = np.flatnonzero(np.diff(f) < 0.0)
    if not down.size:
        return float(grid[-1]), float(f[-1])
    k = int(down[0])
    res = minimize_scalar(lambda x: -_polach_reference(x, v, cond), bounds=(grid[k - 1], grid[k + 1]),
                          method="bounded", options={"xatol": 1e-13})
    return float(res.x), float(-res.fun)


# --------------------------------------------------------------------------------------------------
# The printed equations.
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_force_matches_printed_equations(name):
    rng = np.random.default_rng(20)
    xi = rng.uniform(-1.0, 1.0, 500)
    v = rng.uniform(0.5, 30.0, 500)
    got = polach_force(xi, v, name)
    np.testing.assert_allclose(got, _polach_reference(xi, v, CONDITIONS[name]), rtol=1e-12, atol=1e-9)


def test_force_is_zero_at_zero_creepage():
    for name in NAMES:
        for v in (0.0, 0.05, 1.0, 15.0, 30.0):
            assert polach_force(0.0, v, name) == 0.0
    for cond in CONDITIONS_POLACH2005.values():
        assert polach_force(0.0, 15.0, cond, ContactParams(formulation="polach2005")) == 0.0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(xi=st.floats(1e-9, 50.0), v=st.floats(0.0, 40.0), name=st.sampled_from(NAMES),
       formulation=st.sampled_from(("paper", "polach2005")))
def test_force_is_odd_in_creepage(xi, v, name, formulation):
    p = ContactParams(formulation=formulation)
    f_pos = polach_force(xi, v, name, p)
    assert f_pos > 0.0
    assert polach_force(-xi, v, name, p) == -f_pos


@settings(max_examples=300, deadline=None, derandomize=True)
@given(xi=st.floats(-1e3, 1e3), v=st.floats(-40.0, 40.0), mu_0=st.floats(0.01, 1.0), k_s=st.floats(0.01, 1.0),
       k_ratio=st.floats(0.0, 1.0), d=st.floats(0.01, 1.0), b=st.floats(0.0, 5.0))
def test_force_never_exceeds_friction_limit(xi, v, mu_0, k_s, k_ratio, d, b):
    """With k_S <= k_A <= 1 the bracket of eq. (20) stays below pi/2, so |F_a| <= mu F_N <= mu_0 F_N."""
    k_a = k_s + k_ratio * (1.0 - k_s)
    cond = PolachCondition(mu_0=mu_0, k_a=k_a, k_s=k_s, d=d, b=b)
    v_ref = max(abs(v), 0.1)
    mu = mu_0 * ((1 - d) * math.exp(-b * abs(xi) * v_ref) + d)
    assert abs(polach_force(xi, v, cond)) <= mu * F_N * (1 + 1e-12)


def test_saturates_to_mu_fn_without_friction_decay():
    """B = 0: mu = mu_0 at every slip speed; eq. (20) rises monotonically to mu_0 F_N."""
    cond = PolachCondition(mu_0=0.4, k_a=1.0, k_s=0.4, d=0.6, b=0.0)
    xi = np.geomspace(1e-6, 1e4, 2000)
    f = polach_force(xi, 15.0, cond)
    assert np.all(np.diff(f) > 0.0)
    # F = 2 mu F_N / pi (1/(k_A eps) + pi/2 - 1/(k_S eps) + O(eps^-3)) for large eps
    eps = G * A * B * C11 / (4 * F_N * 0.4) * 1e4
    expected = 0.4 * F_N * (1.0 + 2.0 / math.pi * (1.0 / eps - 1.0 / (0.4 * eps)))
    assert f[-1] == pytest.approx(expected, rel=1e-9)
    assert polach_force(1e9, 15.0, cond) == pytest.approx(0.4 * F_N, rel=1e-8)
    # and peak() reports the end of its search interval (no interior maximum)
    xi_star, f_star = peak(cond, 15.0, max_creepage=5.0)
    assert xi_star == pytest.approx(5.0)
    assert f_star == pytest.approx(polach_force(5.0, 15.0, cond))


# --------------------------------------------------------------------------------------------------
# Slope at the origin: the creep stiffness.
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("formulation", ["paper", "polach2005"])
def test_small_creepage_slope_is_creep_stiffness(formulation):
    p = ContactParams(formulation=formulation)
    pi_factor = math.pi if formulation == "polach2005" else 1.0
    h = 1e-8
    slopes = {}
    for name, cond in {**CONDITIONS, **{f"p05_{k}": c for k, c in CONDITIONS_POLACH2005.items()}}.items():
        slope = (polach_force(h, 15.0, cond, p) - polach_force(-h, 15.0, cond, p)) / (2 * h)
        # dF/dxi(0) = 2 F_N / pi (k_A + k_S) G a b C11 / (4 F_N) (x pi): mu cancels
        closed = (cond.k_a + cond.k_s) * G * A * B * C11 / (2.0 * math.pi) * pi_factor
        assert slope == pytest.approx(closed, rel=1e-6)
        assert p.creep_stiffness(cond) == pytest.approx(closed, rel=1e-12)
        slopes[name] = slope
    # independent of mu_0 and D: the four paper conditions share k_A, k_S, so one slope
    paper_slopes = [slopes[n] for n in NAMES]
    assert max(paper_slopes) == pytest.approx(min(paper_slopes), rel=1e-6)


def test_slope_independent_of_mu_and_speed():
    base = CONDITIONS["dry"]
    h = 1e-8
    ref = ContactParams().creep_stiffness(base)
    for mu_0 in (0.01, 0.1, 0.55, 1.5):
        for d in (0.05, 0.5, 1.0):
            cond = PolachCondition(mu_0=mu_0, k_a=base.k_a, k_s=base.k_s, d=d, b=base.b)
            for v in (0.5, 5.0, 30.0):
                slope = (polach_force(h, v, cond) - polach_force(-h, v, cond)) / (2 * h)
                assert slope == pytest.approx(ref, rel=1e-5)


def test_polach2005_epsilon_has_the_extra_pi():
    paper_p, p05 = ContactParams(), ContactParams(formulation="polach2005")
    assert p05.eps_coefficient / paper_p.eps_coefficient == pytest.approx(math.pi, rel=1e-15)
    assert paper_p.eps_coefficient == pytest.approx(G * A * B * C11 / (4 * F_N), rel=1e-15)
    rng = np.random.default_rng(5)
    xi = rng.uniform(-0.5, 0.5, 200)
    v = rng.uniform(1.0, 25.0, 200)
    for cond in CONDITIONS_POLACH2005.values():
        np.testing.assert_allclose(polach_force(xi, v, cond, p05), _polach_reference(xi, v, cond, with_pi=True),
                                   rtol=1e-12, atol=1e-9)
    # With B = 0 friction is constant, and the pi is exactly a rescaling of the creepage.
    cond = PolachCondition(mu_0=0.3, k_a=0.3, k_s=0.1, d=0.4, b=0.0)
    np.testing.assert_allclose(polach_force(xi, 15.0, cond, p05), polach_force(math.pi * xi, 15.0, cond, paper_p),
                               rtol=1e-12)


def test_polach2005_sets_are_the_published_ones():
    """Polach, Wear 258 (2005), recommended dry and wet parameters (A is the paper's D)."""
    dry, wet = CONDITIONS_POLACH2005["dry"], CONDITIONS_POLACH2005["wet"]
    assert (dry.mu_0, dry.k_a, dry.k_s, dry.d, dry.b) == (0.55, 1.00, 0.40, 0.40, 0.60)
    assert (wet.mu_0, wet.k_a, wet.k_s, wet.d, wet.b) == (0.30, 0.30, 0.10, 0.40, 0.20)


# --------------------------------------------------------------------------------------------------
# The adhesion peak.
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("v", [1.0, 4.5, 15.0, 30.0])
def test_peak_agrees_with_numeric_optimisation(name, v):
    cond = CONDITIONS[name]
    xi_ref, f_ref = _reference_peak(cond, v)
    xi_star, f_star = peak(name, v)
    assert f_star == pytest.approx(f_ref, rel=1e-9)
    assert xi_star == pytest.approx(xi_ref, rel=1e-4)
    # a true local maximum of the curve
    assert polach_force(xi_star * 0.99, v, name) < f_star > polach_force(xi_star * 1.01, v, name)


# The peaks at V = 15 m/s of docs/design.md, "Polach formulation" (the paper's curves as printed, per wheel).
DESIGN_PEAKS_15MPS = {"dry": (0.145, 21.3e3), "wet": (0.055, 11.0e3), "low": (0.028, 2.82e3),
                      "very_low": (0.018, 1.49e3)}


@pytest.mark.parametrize("name", NAMES)
def test_peaks_at_15_mps_match_the_design_document(name):
    xi_dn, f_dn = DESIGN_PEAKS_15MPS[name]
    xi_star, f_star = peak(name, 15.0)
    # to the quoted precision: half a unit in the last printed digit (xi to 3 decimals, F to 3 figures)
    assert abs(xi_star - xi_dn) <= 0.0005
    half_unit = 0.5 * 10.0 ** (math.floor(math.log10(f_dn)) - 2)
    assert abs(f_star - f_dn) <= half_unit
    if name == "dry":  # docs/design.md, "Polach formulation": mu at the dry peak, F / F_N = 0.356
        assert f_star / F_N == pytest.approx(0.356, abs=5e-4)


def test_peak_moves_with_speed():
    """docs/design.md, "Polach formulation": dry xi* 0.48 at 1 m/s; the peak creepage falls as the speed rises
    (to about 28 m/s)."""
    assert peak("dry", 1.0)[0] == pytest.approx(0.48, abs=0.005)
    xs = [peak("dry", v)[0] for v in (1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0)]
    assert all(a > b for a, b in zip(xs, xs[1:], strict=False))


@pytest.mark.parametrize("v", [28.0, 30.0, 34.0])
def test_peak_is_first_local_maximum_not_global(v):
    """The paper's dry set (D = 0.6) rises again past the peak towards D mu_0 F_N = 19.8 kN; from about
    27 m/s that tail exceeds the peak within xi <= 1. The adhesion peak is still the first maximum."""
    xi_ref, f_ref = _reference_peak(CONDITIONS["dry"], v)
    assert 0.1 < xi_ref < 0.2
    assert polach_force(1.0, v, "dry") > f_ref  # the tail is higher: a global search would return xi = 1
    for max_creepage in (1.0, 1.5, 100.0):
        xi_star, f_star = peak("dry", v, max_creepage=max_creepage)
        assert xi_star == pytest.approx(xi_ref, rel=1e-4)
        assert f_star == pytest.approx(f_ref, rel=1e-9)


def test_peak_kernel_agrees_with_peak():
    """The compiled peak finder (per-step metrics of the env) against peak() over speeds and conditions."""
    for formulation, conds in (("paper", CONDITIONS), ("polach2005", CONDITIONS_POLACH2005)):
        p = ContactParams(formulation=formulation)
        for v in (0.0, 0.05, 0.3, 1.0, 4.5, 10.0, 15.0, 22.0, 28.0, 30.0, 34.0, 40.0):
            for cond in conds.values():
                for max_creepage in (0.5, 1.5, 100.0):
                    xk, fk = peak_kernel(v, p.v_reg, p.f_n, p.eps_coefficient, cond.pack(), max_creepage)
                    xp, fp = peak(cond, v, p, max_creepage=max_creepage)
                    assert xk == pytest.approx(xp, rel=1e-5)
                    assert fk == pytest.approx(fp, rel=1e-9)


# --------------------------------------------------------------------------------------------------
# Creepage (23) and its regularisation; vectorisation.
# --------------------------------------------------------------------------------------------------


def test_creepage_eq23_and_regularisation():
    p = ContactParams()
    assert creepage(16.5, 15.0, p) == pytest.approx((16.5 - 15.0) / 15.0, rel=1e-15)
    assert creepage(-3.0, -2.0, p) == pytest.approx((-3.0 + 2.0) / 2.0, rel=1e-15)
    # below v_reg the divisor is v_reg: finite at standstill
    assert creepage(0.01, 0.0, p) == pytest.approx(0.01 / p.v_reg, rel=1e-15)
    assert creepage(0.06, 0.05, p) == pytest.approx(0.01 / p.v_reg, rel=1e-15)
    assert np.isfinite(polach_force(creepage(1.0, 0.0, p), 0.0, "dry"))


def test_vectorised_and_broadcasting():
    xi = np.linspace(-0.3, 0.3, 7)[:, None]
    v = np.array([0.0, 1.0, 15.0])
    out = polach_force(xi, v, "wet")
    assert out.shape == (7, 3)
    for i in range(7):
        for j in range(3):
            assert out[i, j] == pytest.approx(polach_force(float(xi[i, 0]), float(v[j]), "wet"), rel=1e-15)
    assert isinstance(polach_force(0.1, 15.0, "dry"), float)
    assert polach_force([0.1, 0.2], 15.0, "dry").shape == (2,)


def test_bad_contact_inputs_raise():
    with pytest.raises(ValueError, match="creepage"):
        polach_force(np.array([0.1, np.nan]), 15.0, "dry")
    with pytest.raises(ValueError, match="condition"):
        polach_force(0.1, 15.0, "icy")
    with pytest.raises(ValueError, match="max_creepage"):
        peak("dry", 15.0, max_creepage=0.0)
