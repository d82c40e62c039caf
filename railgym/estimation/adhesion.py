"""The adhesion force from the estimated load torque: paper eq. (18) inverted.

    F_a = n_i T_L / (2 r)          [N] per wheel (two wheels share the axle torque)
    sigma_F = n_i / (2 r) sqrt(P[5, 5])

F_a is linear in T_L, so its variance is exactly ``(n_i / 2 r)^2 Var(T_L)`` under the filter's Gaussian
posterior. The same constants as ``DrivetrainParams.adhesion_force`` (the plant's eq. 18).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from railgym.physics.drivetrain import DrivetrainParams

T_L_INDEX = 5


class AdhesionEstimate(NamedTuple):
    """Adhesion force per wheel [N] and its standard deviation [N] (scalars or arrays)."""

    force_n: float | np.ndarray
    std_n: float | np.ndarray


@nb.njit(cache=True)
def adhesion_kernel(t_l, var_t_l, n_i, r):
    """(F_a [N], its standard deviation [N]) from T_L [N m] and Var(T_L) [N^2 m^2], eq. (18)."""
    g = n_i / (2.0 * r)
    return g * t_l, g * math.sqrt(max(var_t_l, 0.0))


def _drivetrain(drivetrain: DrivetrainParams | None) -> DrivetrainParams:
    return DrivetrainParams.paper() if drivetrain is None else drivetrain


def adhesion_force(t_l, drivetrain: DrivetrainParams | None = None):
    """F_a = n_i T_L / (2 r) [N] for a load torque (or array of them) [N m]."""
    d = _drivetrain(drivetrain)
    return d.n_i * np.asarray(t_l, dtype=float) / (2.0 * d.r) if np.ndim(t_l) else d.n_i * float(t_l) / (2.0 * d.r)


def adhesion_force_estimate(x_hat, P, drivetrain: DrivetrainParams | None = None) -> AdhesionEstimate:
    """F_a and its standard deviation from a filter state and covariance.

    ``x_hat`` (6,) with ``P`` (6, 6), or sequences: ``x_hat`` (n, 6) with ``P`` either (n, 6, 6) or the
    diagonal sequence (n, 6) that ``EKF.run(..., return_covariance=True)`` returns.
    """
    d = _drivetrain(drivetrain)
    g = d.n_i / (2.0 * d.r)
    x = np.asarray(x_hat, dtype=float)
    p = np.asarray(P, dtype=float)
    if x.shape == (6,) and p.shape == (6, 6):
        return AdhesionEstimate(g * float(x[T_L_INDEX]), g * math.sqrt(max(float(p[T_L_INDEX, T_L_INDEX]), 0.0)))
    if x.ndim == 2 and x.shape[1] == 6:
        if p.shape == x.shape:
            var = p[:, T_L_INDEX]
        elif p.shape == (x.shape[0], 6, 6):
            var = p[:, T_L_INDEX, T_L_INDEX]
        else:
            raise ValueError(f"adhesion_force_estimate: P must have shape {(x.shape[0], 6)} or "
                             f"{(x.shape[0], 6, 6)} for x_hat of shape {x.shape}, got {p.shape}")
        return AdhesionEstimate(g * x[:, T_L_INDEX], g * np.sqrt(np.maximum(var, 0.0)))
    raise ValueError(f"adhesion_force_estimate: x_hat must have shape (6,) or (n, 6) and P a matching "
                     f"covariance, got {x.shape} and {p.shape}")
