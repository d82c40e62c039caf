"""Independent references for the physics tests: written from the paper's equations and textbook circuits,
never by calling railgym's kernels."""

from __future__ import annotations

import math

import numpy as np

GRAVITY = 9.80665  # [m/s^2]


def thevenin_torque(r_s, r_r, l_s, l_r, l_m, n_p, u_peak, f_supply, omega_m):
    """Steady-state air-gap torque [N m] of the T-equivalent circuit, via its Thevenin equivalent.

    Peak (amplitude-invariant) phasors: the air-gap power of three phases is 3/2 |I_r|^2 R_r / s, and
    T = P_ag n_p / omega_s. With the stator branch and magnetising branch reduced to a Thevenin source
    V_th = U j X_m / (R_s + j (X_ls + X_m)), Z_th = (R_s + j X_ls) j X_m / (R_s + j (X_ls + X_m)):
    T = 3/2 n_p / omega_s |V_th|^2 (R_r/s) / ((R_th + R_r/s)^2 + (X_th + X_lr)^2).
    """
    w_s = 2.0 * math.pi * f_supply
    slip = (w_s - n_p * omega_m) / w_s
    if slip == 0.0:
        return 0.0
    x_ls, x_lr, x_m = w_s * (l_s - l_m), w_s * (l_r - l_m), w_s * l_m
    denom = complex(r_s, x_ls + x_m)
    v_th = u_peak * 1j * x_m / denom
    z_th = complex(r_s, x_ls) * 1j * x_m / denom
    rr_s = r_r / slip
    return 1.5 * n_p / w_s * abs(v_th) ** 2 * rr_s / ((z_th.real + rr_s) ** 2 + (z_th.imag + x_lr) ** 2)


def breakdown_torque(r_s, r_r, l_s, l_r, l_m, n_p, u_peak, f_supply):
    """Maximum motoring torque of the Thevenin circuit (at s = R_r / |Z_th + j X_lr|) [N m]."""
    w_s = 2.0 * math.pi * f_supply
    x_ls, x_lr, x_m = w_s * (l_s - l_m), w_s * (l_r - l_m), w_s * l_m
    denom = complex(r_s, x_ls + x_m)
    v_th = u_peak * 1j * x_m / denom
    z_th = complex(r_s, x_ls) * 1j * x_m / denom
    return 1.5 * n_p / w_s * abs(v_th) ** 2 / (2.0 * (z_th.real + math.hypot(z_th.real, z_th.imag + x_lr)))


def motor_params_tuple(m):
    return m.r_s, m.r_r, m.l_s, m.l_r, m.l_m, m.n_p


def paper_motor_rhs(x, u_a, u_b, t_load, r_s, r_r, l_s, l_r, l_m, n_p, j_eqv, c_v):
    """Eqs (6)-(10) as printed, with the 3/2 torque constant in (10) (the paper's (10) has it too)."""
    i_a, i_b, p_a, p_b, w = x
    sigma = 1.0 - l_m**2 / (l_s * l_r)  # (12)
    sl = sigma * l_s
    a = r_s / sl + l_m**2 * r_r / (sl * l_r**2)
    we = n_p * w
    return np.array([
        -a * i_a + l_m * r_r / (sl * l_r**2) * p_a + l_m / (sl * l_r) * we * p_b + u_a / sl,  # (6)
        -a * i_b - l_m / (sl * l_r) * we * p_a + l_m * r_r / (sl * l_r**2) * p_b + u_b / sl,  # (7)
        r_r * l_m / l_r * i_a - r_r / l_r * p_a - we * p_b,  # (8)
        r_r * l_m / l_r * i_b + we * p_a - r_r / l_r * p_b,  # (9)
        (1.5 * n_p * l_m / l_r * (p_a * i_b - p_b * i_a) - c_v * w - t_load) / j_eqv,  # (10)
    ])


def polach(xi, v, mu_0, k_a, k_s, d, b, f_n, g, a, bb, c11, v_reg, with_pi=False):
    """Eqs (20)-(22) as printed (per wheel), with v -> max(|v|, v_reg) as documented in contact.py."""
    v_ref = max(abs(v), v_reg)
    mu = mu_0 * ((1.0 - d) * math.exp(-b * abs(xi) * v_ref) + d)  # (21)
    eps = g * a * bb * c11 / (4.0 * f_n * mu) * xi * (math.pi if with_pi else 1.0)  # (22)
    return 2.0 * f_n * mu / math.pi * (k_a * eps / (1.0 + (k_a * eps) ** 2) + math.atan(k_s * eps))  # (20)
