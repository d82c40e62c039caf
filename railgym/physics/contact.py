"""Polach wheel-rail contact: paper eqs (20)-(23), and Polach's 2005 published parameterisation.

As printed in the paper (the default, ``formulation="paper"``)::

    F_a   = 2 F_N mu / pi * ( k_A eps / (1 + (k_A eps)^2) + arctan(k_S eps) )   (20)
    mu    = mu_0 ((1 - D) exp(-B w) + D),   w = |xi| V  (slip speed)          (21)
    eps   = G a b C_11 / (4 F_N mu) * xi                                      (22)
    xi    = (omega_w r - V) / V                                               (23)

Polach, "Creep forces in simulations of traction vehicles running on adhesion limit", Wear 258 (2005)
992-1000 (``formulation="polach2005"``) writes ``eps = (1/4) G pi a b c_11 / (Q mu) * s`` (with the pi the
paper drops) and ``mu = mu_0 ((1 - A) exp(-B w) + A)``: the paper's ``D`` is Polach's ``A`` (the ratio of
the friction at infinite slip speed to mu_0). Polach's recommended dry and wet sets differ from Table 1
(see ``CONDITIONS_POLACH2005``); the paper's low and very-low sets have no traced source.

Side by side (the two published tables):

| set | mu_0 | k_A | k_S | D (= A) | B [s/m] | eps has pi |
|---|---|---|---|---|---|---|
| paper dry | 0.55 | 1.00 | 0.40 | 0.60 | 0.40 | no |
| paper wet | 0.30 | 1.00 | 0.40 | 0.20 | 0.40 | no |
| paper low | 0.06 | 1.00 | 0.40 | 0.20 | 0.40 | no |
| paper very low | 0.03 | 1.00 | 0.40 | 0.10 | 0.40 | no |
| Polach 2005 dry | 0.55 | 1.00 | 0.40 | 0.40 | 0.60 | yes |
| Polach 2005 wet | 0.30 | 0.30 | 0.10 | 0.40 | 0.20 | yes |

Regularisation near V = 0. Eq. (23) divides by V, so at standstill any slip is an infinite creepage.
railgym uses ``xi = (omega_w r - V) / max(|V|, v_reg)`` with ``v_reg = 0.1 m/s`` by default
(``ContactParams.v_reg``), and the slip speed ``w = |xi| max(|V|, v_reg)`` (= ``|omega_w r - V|``). Above
``v_reg`` this is eq. (23) exactly; below it the contact behaves like a stiff viscous coupling whose
creep force still saturates at ``mu F_N``. The force is odd in the creepage for any speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.optimize import minimize_scalar

from railgym._validation import check_choice, check_positive, check_range

# Indices of the packed condition vector (5 floats) used by the kernels.
C_MU0, C_KA, C_KS, C_D, C_B = 0, 1, 2, 3, 4
CONDITION_SIZE = 5


@dataclass(frozen=True, kw_only=True)
class PolachCondition:
    """One rail condition: friction and Polach reduction factors.

    | field | symbol | unit | range |
    |---|---|---|---|
    | mu_0 | mu_0 | - | (0, 2] maximum friction coefficient (zero slip speed) |
    | k_a | k_A | - | [k_S, 1] reduction factor in the adhesion area |
    | k_s | k_S | - | (0, k_A] reduction factor in the slip area |
    | d | D (Polach's A) | - | (0, 1] friction at infinite slip speed / mu_0 |
    | b | B | s/m | >= 0 exponential decay of friction with slip speed |
    """

    mu_0: float
    k_a: float
    k_s: float
    d: float
    b: float

    def __post_init__(self) -> None:
        owner = "PolachCondition"
        check_range(owner, "mu_0", self.mu_0, 0.0, 2.0, lo_open=True)
        check_range(owner, "k_s", self.k_s, 0.0, 1.0, lo_open=True)
        check_range(owner, "k_a", self.k_a, 0.0, 1.0, lo_open=True)
        if self.k_s > self.k_a:
            raise ValueError(
                f"{owner}: k_s must be <= k_a (Polach: k_S <= k_A <= 1), got k_s={self.k_s}, k_a={self.k_a}"
            )
        check_range(owner, "d", self.d, 0.0, 1.0, lo_open=True)
        check_range(owner, "b", self.b, 0.0, 100.0)

    def pack(self) -> np.ndarray:
        return np.array([self.mu_0, self.k_a, self.k_s, self.d, self.b], dtype=float)


#: Table 1 of the paper, with mu_0 from its schedule (dry 0.55, wet 0.3, low 0.06, very low 0.03).
CONDITIONS: dict[str, PolachCondition] = {
    "dry": PolachCondition(mu_0=0.55, k_a=1.0, k_s=0.4, d=0.6, b=0.4),
    "wet": PolachCondition(mu_0=0.30, k_a=1.0, k_s=0.4, d=0.2, b=0.4),
    "low": PolachCondition(mu_0=0.06, k_a=1.0, k_s=0.4, d=0.2, b=0.4),
    "very_low": PolachCondition(mu_0=0.03, k_a=1.0, k_s=0.4, d=0.1, b=0.4),
}

#: Polach (2005), Table 2: the published dry and wet sets (use with ``formulation="polach2005"``).
CONDITIONS_POLACH2005: dict[str, PolachCondition] = {
    "dry": PolachCondition(mu_0=0.55, k_a=1.00, k_s=0.40, d=0.40, b=0.60),
    "wet": PolachCondition(mu_0=0.30, k_a=0.30, k_s=0.10, d=0.40, b=0.20),
}

FORMULATIONS = ("paper", "polach2005")


@dataclass(frozen=True, kw_only=True)
class ContactParams:
    """Contact geometry and load, SI units (paper values as defaults via :meth:`paper`).

    | field | symbol | unit | paper |
    |---|---|---|---|
    | f_n | F_N | N | 60e3, normal force per wheel |
    | g | G | N/m^2 | 8.4e10, shear modulus |
    | a | a | m | 1.5e-3, contact semi-axis (longitudinal) |
    | b | b | m | 7.5e-3, contact semi-axis (lateral) |
    | c11 | C_11 | - | 4.12, Kalker coefficient |
    | formulation | - | - | "paper" (eq. 22 as printed) or "polach2005" (with pi) |
    | v_reg | - | m/s | 0.1, creepage regularisation speed (not in the paper) |
    """

    f_n: float = 60e3
    g: float = 8.4e10
    a: float = 1.5e-3
    b: float = 7.5e-3
    c11: float = 4.12
    formulation: str = "paper"
    v_reg: float = 0.1

    def __post_init__(self) -> None:
        owner = "ContactParams"
        for name in ("f_n", "g", "a", "b", "c11", "v_reg"):
            check_positive(owner, name, getattr(self, name))
        check_choice(owner, "formulation", self.formulation, FORMULATIONS)

    @classmethod
    def paper(cls) -> ContactParams:
        return cls()

    @property
    def eps_coefficient(self) -> float:
        """``eps / (xi / mu)``: ``G a b C11 / (4 F_N)``, times pi for Polach 2005 [-]."""
        c = self.g * self.a * self.b * self.c11 / (4.0 * self.f_n)
        return c * math.pi if self.formulation == "polach2005" else c

    def creep_stiffness(self, condition: PolachCondition) -> float:
        """Initial slope dF_a/dxi at xi = 0 [N per unit creepage], independent of mu."""
        return 2.0 * self.f_n / math.pi * (condition.k_a + condition.k_s) * self.eps_coefficient


# ----------------------------------------------------------------------------------------------------
# Kernels.
# ----------------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def polach_kernel(xi, w, f_n, eps_coef, mu0, k_a, k_s, d, b):
    """Signed adhesion force per wheel [N] for creepage ``xi`` and slip speed ``w = |xi| V_ref`` [m/s]."""
    mu = mu0 * ((1.0 - d) * math.exp(-b * w) + d)  # (21)
    eps = eps_coef / mu * xi  # (22)
    ke = k_a * eps
    return 2.0 * f_n * mu / math.pi * (ke / (1.0 + ke * ke) + math.atan(k_s * eps))  # (20)


@nb.njit(cache=True, inline="always")
def creepage_kernel(wheel_surface_speed, v, v_reg):
    """Creepage eq. (23), regularised: ``(omega_w r - V) / max(|V|, v_reg)``; returns (xi, V_ref)."""
    vref = max(abs(v), v_reg)
    return (wheel_surface_speed - v) / vref, vref


# ----------------------------------------------------------------------------------------------------
# Python API.
# ----------------------------------------------------------------------------------------------------


def resolve_condition(condition) -> PolachCondition:
    """A condition given by name (one of :data:`CONDITIONS`), as a PolachCondition, or a dict of its fields."""
    if isinstance(condition, PolachCondition):
        return condition
    if isinstance(condition, str):
        if condition not in CONDITIONS:
            raise ValueError(f"rail condition {condition!r} is unknown; allowed names are {tuple(CONDITIONS)} "
                             f"(or give explicit Polach parameters)")
        return CONDITIONS[condition]
    if isinstance(condition, dict):
        allowed = ("mu_0", "k_a", "k_s", "d", "b")
        unknown = sorted(set(condition) - set(allowed))
        if unknown:
            raise ValueError(f"rail condition: unknown field(s) {unknown}; allowed fields are {allowed}")
        return PolachCondition(**condition)
    raise ValueError(f"rail condition must be a name, a PolachCondition or a dict, got {type(condition).__name__}")


def creepage(wheel_surface_speed, speed, params: ContactParams | None = None):
    """Regularised creepage, eq. (23), vectorised: ``(omega_w r - V) / max(|V|, v_reg)``."""
    params = params or ContactParams.paper()
    vref = np.maximum(np.abs(np.asarray(speed, dtype=float)), params.v_reg)
    return (np.asarray(wheel_surface_speed, dtype=float) - speed) / vref


def polach_force(creepage, speed, condition="dry", params: ContactParams | None = None):
    """Signed adhesion force per wheel [N], eqs (20)-(22), vectorised over numpy arrays.

    ``creepage`` [-] and ``speed`` V [m/s] broadcast together; ``condition`` is a name of
    :data:`CONDITIONS` or a :class:`PolachCondition`.
    """
    params = params or ContactParams.paper()
    c = resolve_condition(condition)
    xi = np.asarray(creepage, dtype=float)
    if not np.all(np.isfinite(xi)):
        raise ValueError("polach_force: creepage must be finite")
    vref = np.maximum(np.abs(np.asarray(speed, dtype=float)), params.v_reg)
    w = np.abs(xi) * vref
    mu = c.mu_0 * ((1.0 - c.d) * np.exp(-c.b * w) + c.d)
    eps = params.eps_coefficient / mu * xi
    ke = c.k_a * eps
    out = 2.0 * params.f_n * mu / np.pi * (ke / (1.0 + ke * ke) + np.arctan(c.k_s * eps))
    return out if out.ndim else float(out)


def peak(condition="dry", speed: float = 15.0, params: ContactParams | None = None,
         max_creepage: float = 1.0) -> tuple[float, float]:
    """(creepage at the adhesion peak, peak force per wheel [N]) for traction (xi > 0) at ``speed``.

    The search covers ``(0, max_creepage]``. Where the force still rises at ``max_creepage`` (at very low
    speed friction hardly falls with creepage, so there is no interior peak), that end is returned.

    The peak is the *first* local maximum, the end of the rising (stable) branch, not the global maximum:
    past the peak the curve falls and then rises again towards ``D mu_0 F_N`` (eq. 20 with mu -> D mu_0),
    which with the paper's dry set (D = 0.6) exceeds the peak within xi <= 1 above about 27 m/s.
    """
    params = params or ContactParams.paper()
    c = resolve_condition(condition)
    check_positive("peak", "max_creepage", max_creepage)

    def neg(x):
        return -polach_force(x, speed, c, params)

    # Coarse log grid, then a bounded refinement around the first grid point where the force falls.
    grid = np.geomspace(1e-6, max_creepage, 400)
    f = polach_force(grid, speed, c, params)
    down = np.flatnonzero(np.diff(f) < 0.0)
    k = int(down[0]) if down.size else grid.size - 1
    lo = grid[max(k - 1, 0)]
    hi = grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(neg, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12 + 1e-9 * hi})
    xi_star = float(res.x)
    f_star = float(-res.fun)
    if f[k] > f_star:
        xi_star, f_star = float(grid[k]), float(f[k])
    return xi_star, f_star


@nb.njit(cache=True)
def peak_kernel(v, v_reg, f_n, eps_coef, cond, max_creepage):
    """(creepage at the peak, peak force) for traction at speed ``v``: the first local maximum, as :func:`peak`.

    A coarse log grid finds the first creepage where the force falls (the curve is not unimodal: past the
    peak it falls and then rises again towards ``D mu_0 F_N``, see :func:`peak`); a golden-section search
    in log(xi) then refines the bracketing cells. Where the force still rises at ``max_creepage`` (very low
    speed), that end is returned. Agrees with :func:`peak` to about 1e-6 relative in xi (tests/physics).
    """
    vref = max(abs(v), v_reg)
    lo0 = math.log(1e-6)
    n = 128  # log-grid ratio about 1.12 for max_creepage ~ 1; resolves the dry peak up to 35 m/s, where it vanishes
    step = (math.log(max_creepage) - lo0) / (n - 1)
    k = n - 1
    f_prev = polach_kernel(1e-6, 1e-6 * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
    for j in range(1, n):
        xj = math.exp(lo0 + j * step)
        fj = polach_kernel(xj, xj * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
        if fj < f_prev:
            k = j - 1
            break
        f_prev = fj
    # Bracket the first local maximum by its neighbouring grid cells (the last cell if the force never falls).
    lo = lo0 + max(k - 1, 0) * step
    hi = lo0 + min(k + 1, n - 1) * step
    g = 0.6180339887498949
    a = hi - g * (hi - lo)
    b = lo + g * (hi - lo)
    xa = math.exp(a)
    xb = math.exp(b)
    fa = polach_kernel(xa, xa * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
    fb = polach_kernel(xb, xb * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
    for _ in range(45):
        if fa < fb:
            lo = a
            a = b
            fa = fb
            b = lo + g * (hi - lo)
            xb = math.exp(b)
            fb = polach_kernel(xb, xb * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
        else:
            hi = b
            b = a
            fb = fa
            a = hi - g * (hi - lo)
            xa = math.exp(a)
            fa = polach_kernel(xa, xa * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
    x = math.exp(0.5 * (lo + hi))
    fx = polach_kernel(x, x * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
    if k == n - 1:  # still rising at max_creepage
        xe = max_creepage
        fe = polach_kernel(xe, xe * vref, f_n, eps_coef, cond[0], cond[1], cond[2], cond[3], cond[4])
        if fe > fx:
            return xe, fe
    return x, fx
