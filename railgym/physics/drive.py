"""Torque-command drive: rotor-flux-oriented control (RFOC) with dq current PI loops.

At each drive sample (period ``T_s``) the drive

1. takes the rotor flux vector and the motor speed from its *flux source* (the plant's true state, or an
   estimator: the kernel only sees numbers) and the measured stator currents;
2. limits the torque command to ``min(T_max, P_max / |omega_m|)`` and sets the flux reference
   ``psi* = (1 - r_fw) psi_n min(1, omega_base / |omega_m|)``: the 1/omega law above base speed, lowered
   further by field weakening, an integrator ``r_fw`` (rate ``fw_bandwidth``). While the voltage limits
   the torque current below the command (step 3) it seeks the flux that allows the most torque: each
   sample it compares the steady-state voltage-limited torque at 2 % less flux and steps towards the larger
   (``FW_SEEK_RATE`` x ``fw_bandwidth``), so an excessive command settles on the drive's steady-state
   capability (railgym.physics.capability; within 1 % on both presets from base speed to 2.6x it).
   Otherwise it follows the last sample's modulation ``|u| / u_max``: it grows above 0.95 and decays
   below, so that the drive does not run out of voltage for the torque current above base speed;
3. computes ``i_d* = psi* / L_m + PI_psi(psi* - |psi|)`` and ``i_q* = T* / (3/2 n_p L_m/L_r |psi|)``,
   limited so that ``|i*| <= I_max`` with the d axis given priority, and so that the steady state at the
   flux reference needs at most 0.95 ``u_max`` (``IQ_MODULATION``; the largest such ``|i_q|`` by bisection
   on ``u_d = R_s i_d - omega_e sigma L_s i_q``, ``u_q = R_s i_q + omega_e L_s i_d``), so that an
   unreachable ``i_q*`` cannot keep the q loop saturated and drive the flux down. The flux PI (gains
   ``K_p = omega_psi L_r / (R_r L_m)``, ``K_i = omega_psi / L_m``: it cancels the rotor time constant of
   ``psi = L_m i_d / (1 + s L_r/R_r)``, closing with bandwidth ``flux_bandwidth``) removes the flux
   deficit that the held voltage leaves: the loops regulate the sampled currents while the frame turns
   by ``omega_e T_s`` over a sample, so the sample-average i_d is below the sampled one
   (docs/tuning.md has what each of these pieces fixed, measured);
4. runs PI current loops in the rotor-flux frame with decoupling feedforward. In that frame the stator
   equations are (from eqs (6)-(9))::

       sigma L_s di_d/dt = -R' i_d + omega_e sigma L_s i_q + L_m R_r / L_r^2 psi + u_d
       sigma L_s di_q/dt = -R' i_q - omega_e sigma L_s i_d - n_p omega_m L_m / L_r psi + u_q

   with ``R' = R_s + R_r L_m^2 / L_r^2``. The feedforward cancels the cross terms, leaving
   ``sigma L_s di/dt = -R' i + u'``; the PI gains ``K_p = sigma L_s omega_c``, ``K_i = R' omega_c``
   cancel its pole, so each loop closes with bandwidth ``omega_c`` (``current_bandwidth``);
5. limits ``|u| <= V_dc / sqrt(3)`` (the linear range of space-vector modulation), the d axis (flux) first
   and the q axis (torque) with the remaining voltage, with clamping anti-windup (a clipped axis's
   integrator holds while it saturates);
6. rotates the voltage back to (alpha, beta) at the flux angle advanced by ``omega_e T_s / 2``, since the
   voltage is held over the sample while the flux turns by ``omega_e T_s``.

The voltage is held constant over each sample (the inverter's average model, no switching ripple).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from railgym._validation import check_positive, check_range
from railgym.physics.motor import (
    M_KT,
    M_LM,
    M_LR,
    M_LS,
    M_NP,
    M_RR,
    M_RS,
    MOTOR_BLOCK_SIZE,
    MotorParams,
)

D_TS, D_PSIN, D_IMAX, D_UMAX, D_TMAX, D_PMAX, D_WBASE, D_KP, D_KI, D_SLS, D_KPF, D_KIF, D_KFW = (
    16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28)
DRIVE_VECTOR_SIZE = 29

# Drive state: the two PI integrators [V], the applied torque reference [N m], the last |u|/u_max.
DS_ID, DS_IQ, DS_TREF, DS_UMOD, DS_IDREF, DS_IQREF, DS_FLUX, DS_FW = 0, 1, 2, 3, 4, 5, 6, 7
DRIVE_STATE_SIZE = 8
FW_MODULATION = 0.95  # voltage-feedback field weakening keeps |u| / u_max at or below this
FW_SEEK_RATE = 0.1  # flux-seeking step per sample, as a fraction of fw_bandwidth * T_s
IQ_BISECTIONS = 16  # halvings of the voltage-limited torque-current search in the drive
IQ_MODULATION = 0.95  # the torque current is limited to what a steady state within this modulation allows
FW_MAX_REDUCTION = 0.9  # it may lower the flux reference to 10 % of the 1/omega law at most


@dataclass(frozen=True, kw_only=True)
class TorqueDriveParams:
    """RFOC torque drive, SI units.

    | field | unit | meaning |
    |---|---|---|
    | motor | - | the drive's model of the motor (may differ from the plant's) |
    | sample_period | s | control and voltage-hold period T_s |
    | flux_ref | Wb | rated rotor flux psi_n |
    | current_limit | A | stator current limit (peak, amplitude-invariant) |
    | dc_link_voltage | V | DC-link voltage; |u| <= V_dc / sqrt(3) |
    | torque_limit | N m | maximum torque at the motor shaft |
    | power_limit | W | maximum mechanical power (torque limit P_max / |omega_m| above it) |
    | base_speed | rad/s | motor speed above which the flux is weakened as 1/omega |
    | current_bandwidth | rad/s | closed-loop bandwidth of the current loops |
    | flux_bandwidth | rad/s | closed-loop bandwidth of the rotor-flux loop (0: indirect flux control only) |
    | fw_bandwidth | 1/s | integration rate of the voltage-feedback field weakening (0: the 1/omega law only) |
    """

    motor: MotorParams
    sample_period: float
    flux_ref: float
    current_limit: float
    dc_link_voltage: float
    torque_limit: float
    power_limit: float
    base_speed: float
    current_bandwidth: float
    flux_bandwidth: float = 20.0
    fw_bandwidth: float = 50.0

    def __post_init__(self) -> None:
        owner = "TorqueDriveParams"
        if not isinstance(self.motor, MotorParams):
            raise ValueError(f"{owner}.motor must be a MotorParams, got {type(self.motor).__name__}")
        for name in ("sample_period", "flux_ref", "current_limit", "dc_link_voltage", "torque_limit",
                     "power_limit", "base_speed", "current_bandwidth"):
            check_positive(owner, name, getattr(self, name))
        check_range(owner, "sample_period", self.sample_period, 1e-6, 1e-2)
        # A discrete PI loop closed above ~1/(2 T_s) is not stable with a one-sample hold.
        check_range(owner, "current_bandwidth", self.current_bandwidth, 0.0, 0.5 / self.sample_period,
                    lo_open=True)
        # The flux loop must be well inside the current loop it commands.
        check_range(owner, "flux_bandwidth", self.flux_bandwidth, 0.0, 0.2 * self.current_bandwidth)
        check_range(owner, "fw_bandwidth", self.fw_bandwidth, 0.0, 0.2 / self.sample_period)
        i_mag = self.flux_ref / self.motor.l_m
        if i_mag >= self.current_limit:
            raise ValueError(
                f"{owner}.current_limit must exceed the magnetising current flux_ref/l_m = {i_mag:.4g} A, "
                f"got {self.current_limit}"
            )

    @property
    def max_voltage(self) -> float:
        return self.dc_link_voltage / math.sqrt(3.0)

    def pack(self) -> np.ndarray:
        m = self.motor
        d = np.zeros(DRIVE_VECTOR_SIZE)
        d[:MOTOR_BLOCK_SIZE] = m.pack(1.0, 0.0)  # the drive needs no mechanical constants
        d[D_TS], d[D_PSIN], d[D_IMAX] = self.sample_period, self.flux_ref, self.current_limit
        d[D_UMAX], d[D_TMAX], d[D_PMAX] = self.max_voltage, self.torque_limit, self.power_limit
        d[D_WBASE] = self.base_speed
        sls = m.sigma * m.l_s
        r_eq = m.r_s + m.r_r * m.l_m**2 / m.l_r**2
        d[D_KP], d[D_KI], d[D_SLS] = sls * self.current_bandwidth, r_eq * self.current_bandwidth, sls
        d[D_KPF] = self.flux_bandwidth * m.rotor_time_constant / m.l_m
        d[D_KIF] = self.flux_bandwidth / m.l_m
        d[D_KFW] = self.fw_bandwidth
        return d

    def flux_reference(self, omega_m: float) -> float:
        """The rotor-flux reference ``psi_n min(1, omega_base / |omega_m|)`` [Wb] at motor speed ``omega_m``."""
        w = abs(float(omega_m))
        return self.flux_ref * min(1.0, self.base_speed / w) if w > 0.0 else self.flux_ref

    def torque_available(self, omega_m):
        """The drive's torque limit ``min(T_max, P_max/|omega_m|)`` [N m] at motor speed ``omega_m``."""
        w = np.abs(np.asarray(omega_m, dtype=float))
        return np.minimum(self.torque_limit, self.power_limit / np.maximum(w, 1e-9))


def new_drive_state() -> np.ndarray:
    return np.zeros(DRIVE_STATE_SIZE)


@nb.njit(cache=True, inline="always")
def _steady_voltage(i_d, i_q, omega_m, d):
    """Steady-state stator voltage magnitude in the rotor-flux frame at currents (i_d, i_q), i_d > 0."""
    w_e = d[M_NP] * omega_m + d[M_RR] * i_q / (d[M_LR] * i_d)
    return math.hypot(d[M_RS] * i_d - w_e * d[D_SLS] * i_q, d[M_RS] * i_q + w_e * d[M_LS] * i_d)


@nb.njit(cache=True)
def voltage_iq_limit(i_d, omega_m, sign, hi, u_lim, n_iter, d):
    """Largest |i_q| <= ``hi`` (torque current of sign ``sign``) whose steady state at flux current
    ``i_d`` > 0 needs at most the voltage ``u_lim`` (bisection, ``n_iter`` halvings of ``hi``); 0 when even
    ``i_q = 0`` needs more. Shared by the drive (``IQ_MODULATION``, 16 halvings: ~0.02 A on ``traction``)
    and railgym.physics.capability."""
    if _steady_voltage(i_d, sign * hi, omega_m, d) <= u_lim:
        return hi
    lo = 0.0
    if _steady_voltage(i_d, 0.0, omega_m, d) > u_lim:
        return 0.0
    # Motoring, |u| rises monotonically with |i_q| (railgym.physics.capability). Braking, the negative slip
    # lowers omega_e and |u| need not be monotone; the bisection keeps a feasible lower end, so the limit it
    # returns is feasible, at worst below the largest one (conservative braking torque above base speed).
    for _ in range(n_iter):
        mid = 0.5 * (lo + hi)
        if _steady_voltage(i_d, sign * mid, omega_m, d) <= u_lim:
            lo = mid
        else:
            hi = mid
    return lo


@nb.njit(cache=True)
def drive_kernel(i_a, i_b, psi_a, psi_b, omega_m, t_cmd, d, state, u_out):
    """One drive sample: write the held (alpha, beta) voltage into ``u_out``; update ``state``.

    ``psi_a, psi_b, omega_m`` come from the flux source (true or estimated). Returns the applied torque
    reference after the torque, power and current limits [N m].
    """
    psi_n = d[D_PSIN]
    psi = math.hypot(psi_a, psi_b)
    if psi > 1e-9:
        c, s = psi_a / psi, psi_b / psi
    else:
        c, s = 1.0, 0.0
    psi_f = max(psi, 0.05 * psi_n)  # guards the torque-to-current division during magnetisation
    i_d = c * i_a + s * i_b
    i_q = -s * i_a + c * i_b

    w_abs = abs(omega_m)
    psi_ref = psi_n
    if w_abs > d[D_WBASE]:
        psi_ref = psi_n * d[D_WBASE] / w_abs
    r_fw = state[DS_FW]
    psi_ref *= 1.0 - r_fw
    t_lim = d[D_TMAX]
    if w_abs * t_lim > d[D_PMAX]:
        t_lim = d[D_PMAX] / w_abs
    t_ref = min(max(t_cmd, -t_lim), t_lim)

    lm, lr, n_p = d[M_LM], d[M_LR], d[M_NP]
    i_max = d[D_IMAX]
    e_psi = psi_ref - psi
    id_ref = psi_ref / lm + d[D_KPF] * e_psi + state[DS_FLUX]
    id_unsat = id_ref
    id_ref = min(max(id_ref, 0.0), i_max)
    if id_ref == id_unsat:  # anti-windup: the flux integrator holds while i_d* is limited
        state[DS_FLUX] += d[D_KIF] * d[D_TS] * e_psi
    iq_ref = t_ref / (d[M_KT] * psi_f)
    iq_max = math.sqrt(max(i_max * i_max - id_ref * id_ref, 0.0))
    # The voltage a steady state at the flux reference would need (not the transient i_d* of the flux loop).
    sign = math.copysign(1.0, iq_ref)
    id_ss = psi_ref / lm
    iq_c = min(abs(iq_ref), iq_max)
    binding = id_ss > 1e-9 and _steady_voltage(id_ss, sign * iq_c, omega_m, d) > IQ_MODULATION * d[D_UMAX]
    # Field weakening, for the next sample. While the voltage limits the torque current below the command,
    # the flux reference moves towards the flux that allows the most torque (it compares the steady-state
    # torque at 2 % less flux); otherwise it follows the modulation (lowered above FW_MODULATION, restored
    # below it).
    if binding:
        u_lim = IQ_MODULATION * d[D_UMAX]
        iq_max = voltage_iq_limit(id_ss, omega_m, sign, iq_c, u_lim, IQ_BISECTIONS, d)
        lower = 0.98 * psi_ref
        hi_lower = math.sqrt(max(i_max * i_max - (lower / lm) ** 2, 0.0))
        iq_lower = voltage_iq_limit(lower / lm, omega_m, sign, hi_lower, u_lim, IQ_BISECTIONS, d)
        gain = lower * iq_lower - psi_ref * iq_max
        step = d[D_KFW] * d[D_TS] * FW_SEEK_RATE
        r_fw += step if gain > 0.0 else -step
        r_fw += d[D_KFW] * d[D_TS] * max(state[DS_UMOD] - FW_MODULATION, 0.0)
    else:
        r_fw += d[D_KFW] * d[D_TS] * (state[DS_UMOD] - FW_MODULATION)
    state[DS_FW] = min(max(r_fw, 0.0), FW_MAX_REDUCTION)
    if iq_ref > iq_max:
        iq_ref = iq_max
    elif iq_ref < -iq_max:
        iq_ref = -iq_max
    t_ref = d[M_KT] * psi_f * iq_ref

    w_r = n_p * omega_m
    w_e = w_r + d[M_RR] * lm / lr * iq_ref / psi_f  # rotor electrical speed + slip frequency
    sls = d[D_SLS]
    e_d = id_ref - i_d
    e_q = iq_ref - i_q
    u_d = d[D_KP] * e_d + state[DS_ID] - w_e * sls * i_q - lm * d[M_RR] / (lr * lr) * psi
    u_q = d[D_KP] * e_q + state[DS_IQ] + w_e * sls * i_d + w_r * lm / lr * psi
    u_mag = math.hypot(u_d, u_q)
    u_max = d[D_UMAX]
    ts = d[D_TS]
    if u_mag > u_max:
        # The d axis (flux) keeps its voltage, the q axis (torque) gets what is left. Scaling both would
        # starve the d-axis decoupling: i_d and the flux then rise, the back-EMF eats the voltage and
        # the drive locks up voltage-saturated at a fraction of the commanded torque.
        sat_d = abs(u_d) > u_max
        if sat_d:
            u_d = math.copysign(u_max, u_d)
        uq_max = math.sqrt(max(u_max * u_max - u_d * u_d, 0.0))
        sat_q = abs(u_q) > uq_max
        if sat_q:
            u_q = math.copysign(uq_max, u_q)
        # Clamping anti-windup: a clipped axis integrates only where it moves its voltage back inside.
        if not sat_d or e_d * u_d < 0.0:
            state[DS_ID] += d[D_KI] * ts * e_d
        if not sat_q or e_q * u_q < 0.0:
            state[DS_IQ] += d[D_KI] * ts * e_q
    else:
        state[DS_ID] += d[D_KI] * ts * e_d
        state[DS_IQ] += d[D_KI] * ts * e_q
    state[DS_TREF] = t_ref
    state[DS_UMOD] = u_mag / u_max
    state[DS_IDREF] = id_ref
    state[DS_IQREF] = iq_ref

    th = 0.5 * w_e * ts
    ca, sa = math.cos(th), math.sin(th)
    cc = c * ca - s * sa
    ss = s * ca + c * sa
    u_out[0] = cc * u_d - ss * u_q
    u_out[1] = ss * u_d + cc * u_q
    return t_ref
