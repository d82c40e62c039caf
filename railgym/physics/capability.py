"""Steady-state torque capability of the RFOC drive: the largest motoring torque the motor can produce at
a held speed within the drive's limits.

``TorqueDriveParams.torque_available`` is the nameplate envelope ``min(T_max, P_max / |omega_m|)``. Above
base speed the inverter's voltage caps the torque far below it (on ``traction`` at 1.5 x base speed the
drive delivers about a third of ``P_max / omega``), so an "achievable traction" built on the nameplate
envelope alone would count traction that no controller can produce. This module computes the physical
ceiling instead, from the motor's steady state in the rotor-flux frame (rotor flux ``psi`` on the d axis,
``i_d = psi / L_m``, slip ``omega_sl = R_r i_q / (L_r i_d)``, ``omega_e = n_p omega_m + omega_sl``)::

    u_d = R_s i_d - omega_e sigma L_s i_q,     u_q = R_s i_q + omega_e L_s i_d,
    T   = 3/2 n_p L_m / L_r psi i_q,

maximised over the flux ``0 < psi <= psi_n min(1, omega_base / |omega_m|)`` (the drive never raises the flux
above its reference law) and ``i_q >= 0`` subject to

* ``|u| <= m u_max`` with ``m`` the modulation the drive's field weakening holds in steady state
  (``FW_MODULATION`` = 0.95; ``modulation=1`` gives the inverter's hard ceiling),
* ``i_d^2 + i_q^2 <= I_max^2``, and the nameplate ``T <= min(T_max, P_max / |omega_m|)``.

For each flux on a grid the largest feasible ``i_q`` is found by the drive's own bisection
(``railgym.physics.drive.voltage_iq_limit``, run to 60 halvings; ``|u|`` rises monotonically with ``i_q``
from ``i_q = 0``, where its derivative is ``2 n_p omega i_d (1 - sigma) L_s R_s + ...`` > 0); the grid
maximum is then refined by golden-section search on the flux. The env tabulates it once.
"""

from __future__ import annotations

import functools
import math

import numba as nb
import numpy as np

from railgym.physics.drive import FW_MODULATION, TorqueDriveParams, voltage_iq_limit
from railgym.physics.motor import M_KT, M_LM

_BISECTIONS = 60
_FLUX_GRID = 96
_GOLDEN_ITERS = 40


@nb.njit(cache=True)
def _torque_kernel(w, psi, u_lim, i_max, d, out):
    """``out[k, j]``: the largest steady-state motoring torque at speed ``w[k]`` and flux ``psi[k, j]``
    within ``u_lim`` and ``i_max`` (the drive's own voltage-limit search, run to ``_BISECTIONS``)."""
    for k in range(psi.shape[0]):
        for j in range(psi.shape[1]):
            i_d = psi[k, j] / d[M_LM]
            if i_d >= i_max:
                out[k, j] = 0.0
                continue
            hi = math.sqrt(i_max * i_max - i_d * i_d)
            iq = voltage_iq_limit(i_d, w[k], 1.0, hi, u_lim, _BISECTIONS, d)
            out[k, j] = d[M_KT] * psi[k, j] * iq


def _torque(d: np.ndarray, w: np.ndarray, psi: np.ndarray, u_lim: float, i_max: float) -> np.ndarray:
    psi = np.ascontiguousarray(psi, dtype=float)
    out = np.empty_like(psi)
    _torque_kernel(np.ascontiguousarray(w[:, 0], dtype=float), psi, u_lim, i_max, d, out)
    return out


def torque_capability(drive: TorqueDriveParams, omega_m, modulation: float = FW_MODULATION) -> np.ndarray:
    """The drive's steady-state maximum motoring torque [N m] at motor speed(s) ``omega_m`` [rad/s].

    ``modulation`` in (0, 1] is the fraction of ``u_max = V_dc / sqrt(3)`` available in steady state.
    The result is at most ``drive.torque_available(omega_m)`` (the nameplate envelope)."""
    if not isinstance(drive, TorqueDriveParams):
        raise ValueError(f"torque_capability: drive must be a TorqueDriveParams, got {type(drive).__name__}")
    modulation = float(modulation)
    if not 0.0 < modulation <= 1.0:
        raise ValueError(f"torque_capability: modulation must be in (0, 1], got {modulation}")
    w = np.abs(np.asarray(omega_m, dtype=float))
    if not np.all(np.isfinite(w)):
        raise ValueError("torque_capability: omega_m must be finite")
    shape = w.shape
    w = w.reshape(-1, 1)
    u_lim = modulation * drive.max_voltage
    psi_cap = drive.flux_ref * np.minimum(1.0, drive.base_speed / np.maximum(w, 1e-12))
    frac = np.linspace(1.0 / _FLUX_GRID, 1.0, _FLUX_GRID).reshape(1, -1)
    d, i_max = drive.pack(), drive.current_limit
    t_grid = _torque(d, w, psi_cap * frac, u_lim, i_max)
    k = np.argmax(t_grid, axis=1)
    # Golden-section refinement between the neighbours of the best grid flux (the torque is unimodal there).
    a = np.maximum(k - 1, 0).astype(float).reshape(-1, 1)
    b = np.minimum(k + 1, _FLUX_GRID - 1).astype(float).reshape(-1, 1)
    lo, hi = (a + 1.0) / _FLUX_GRID, (b + 1.0) / _FLUX_GRID
    g = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(_GOLDEN_ITERS):
        c1, c2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = _torque(d, w, psi_cap * c1, u_lim, i_max) >= _torque(d, w, psi_cap * c2, u_lim, i_max)
        hi = np.where(left, c2, hi)
        lo = np.where(left, lo, c1)
    t_best = np.maximum(t_grid.max(axis=1, keepdims=True), _torque(d, w, psi_cap * 0.5 * (lo + hi), u_lim, i_max))
    out = np.minimum(t_best[:, 0], drive.torque_available(w[:, 0]))
    return out.reshape(shape)


def capability_table(drive: TorqueDriveParams, omega_top: float, n: int = 241,
                     modulation: float = FW_MODULATION) -> tuple[np.ndarray, np.ndarray]:
    """``(omega, T_cap)`` on ``n`` equally spaced speeds in ``[0, omega_top]`` for ``np.interp``."""
    if not (np.isfinite(omega_top) and omega_top > 0.0):
        raise ValueError(f"capability_table: omega_top must be > 0, got {omega_top}")
    if int(n) < 2:
        raise ValueError(f"capability_table: n must be >= 2, got {n}")
    w = np.linspace(0.0, float(omega_top), int(n))
    return w, torque_capability(drive, w, modulation)


@functools.lru_cache(maxsize=16)
def cached_capability_table(drive: TorqueDriveParams, omega_top: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`capability_table` memoised on the (frozen, hashable) drive parameters; read-only arrays."""
    w, t = capability_table(drive, omega_top)
    w.flags.writeable = False
    t.flags.writeable = False
    return w, t
