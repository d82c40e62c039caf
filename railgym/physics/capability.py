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

For each flux on a grid the largest feasible ``i_q`` is found by bisection (``|u|`` rises monotonically with
``i_q`` from ``i_q = 0``, where its derivative is ``2 n_p omega i_d (1 - sigma) L_s R_s + ...`` > 0); the grid
maximum is then refined by golden-section search on the flux. Pure numpy; the env tabulates it once.
"""

from __future__ import annotations

import functools

import numpy as np

from railgym.physics.drive import FW_MODULATION, TorqueDriveParams

_BISECTIONS = 60
_FLUX_GRID = 96
_GOLDEN_ITERS = 40


def _max_iq(drive: TorqueDriveParams, omega_m: np.ndarray, i_d: np.ndarray, u_lim: float) -> np.ndarray:
    """Largest ``i_q >= 0`` with ``|u| <= u_lim`` and ``|i| <= I_max`` at flux current ``i_d`` (broadcast);
    ``-1`` where even ``i_q = 0`` violates a limit."""
    m = drive.motor
    sls = m.sigma * m.l_s
    w_el = m.n_p * omega_m

    def volt(iq):
        w_e = w_el + m.r_r * iq / (m.l_r * i_d)
        return np.hypot(m.r_s * i_d - w_e * sls * iq, m.r_s * iq + w_e * m.l_s * i_d)

    i_lim = drive.current_limit
    hi = np.sqrt(np.maximum(i_lim**2 - i_d**2, 0.0))
    lo = np.zeros_like(hi)
    ok_hi = volt(hi) <= u_lim
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        good = volt(mid) <= u_lim
        lo = np.where(good, mid, lo)
        hi = np.where(good, hi, mid)
    iq = np.where(ok_hi, np.sqrt(np.maximum(i_lim**2 - i_d**2, 0.0)), lo)
    feasible = (volt(np.zeros_like(i_d)) <= u_lim) & (i_d < i_lim)
    return np.where(feasible, iq, -1.0)


def _torque(drive: TorqueDriveParams, omega_m: np.ndarray, psi: np.ndarray, u_lim: float) -> np.ndarray:
    m = drive.motor
    iq = _max_iq(drive, omega_m, psi / m.l_m, u_lim)
    return np.where(iq >= 0.0, 1.5 * m.n_p * m.l_m / m.l_r * psi * iq, 0.0)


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
    t_grid = _torque(drive, w, psi_cap * frac, u_lim)
    k = np.argmax(t_grid, axis=1)
    # Golden-section refinement between the neighbours of the best grid flux (the torque is unimodal there).
    a = np.maximum(k - 1, 0).astype(float).reshape(-1, 1)
    b = np.minimum(k + 1, _FLUX_GRID - 1).astype(float).reshape(-1, 1)
    lo, hi = (a + 1.0) / _FLUX_GRID, (b + 1.0) / _FLUX_GRID
    g = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(_GOLDEN_ITERS):
        c1, c2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = _torque(drive, w, psi_cap * c1, u_lim) >= _torque(drive, w, psi_cap * c2, u_lim)
        hi = np.where(left, c2, hi)
        lo = np.where(left, lo, c1)
    t_best = np.maximum(t_grid.max(axis=1, keepdims=True), _torque(drive, w, psi_cap * 0.5 * (lo + hi), u_lim))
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
