"""Induction motor in the stationary (alpha, beta) frame: paper eqs (6)-(10), (12) and (17).

State ``x = [i_sa, i_sb, psi_ra, psi_rb, omega_m]`` (stator currents [A], rotor fluxes [Wb], mechanical
rotor speed [rad/s]); input ``u_ab = [u_sa, u_sb]`` [V]; the load torque at the motor shaft ``T_L`` [N m]
(eq. 18) enters the speed equation.

Torque constant. The paper writes ``3 n_p L_m / (2 J L_r)`` in the speed equation (10) but ``n_p L_m / L_r``
in the torque equation (17). Both cannot hold for one machine. With the amplitude-invariant Clarke
transform used for the (alpha, beta) currents of eqs (6)-(9), the electrical input power is
``p = 3/2 (u_sa i_sa + u_sb i_sb)`` and power balance fixes the air-gap torque as

    T_e = 3/2 n_p (L_m / L_r) (psi_ra i_sb - psi_rb i_sa),

so railgym uses the 3/2 factor in both places (checked by the energy-balance test in tests/physics).

The mechanical equation is (10) with the rigid gearbox/wheelset inertia of eq. (19):
``J_eqv d omega_m/dt = T_e - C_v omega_m - T_L``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from railgym._validation import check_nonnegative, check_positive

#: Entries of the packed motor block (a float64 vector), in order. The first entries of every packed
#: parameter vector used by the kernels (plant, drive, estimators) are this block, so the same motor kernel
#: serves all of them; the blocks that follow it take their offsets from ``MOTOR_BLOCK_SIZE``.
MOTOR_FIELDS = ("r_s", "r_r", "l_s", "l_r", "l_m", "n_p", "j", "c_v",
                "c_a", "c_fr", "c_fw", "c_u", "c_ri", "c_rr", "k_t", "sigma")
(M_RS, M_RR, M_LS, M_LR, M_LM, M_NP, M_J, M_CV,
 M_CA, M_CFR, M_CFW, M_CU, M_CRI, M_CRR, M_KT, M_SIGMA) = range(len(MOTOR_FIELDS))
MOTOR_BLOCK_SIZE = len(MOTOR_FIELDS)


@dataclass(frozen=True, kw_only=True)
class MotorParams:
    """Induction-motor parameters, SI units.

    | field | symbol | unit | paper Table 2 |
    |---|---|---|---|
    | r_s | R_s | Ohm | 1.54 |
    | r_r | R_r | Ohm | 1.294 |
    | l_s | L_s | H | 0.1004 |
    | l_r | L_r | H | 0.0969 |
    | l_m | L_m | H | 0.0915 |
    | n_p | n_p | pole pairs | 3 |

    The inertia and viscous friction belong to the drivetrain (``DrivetrainParams``), since eq. (19)
    lumps motor, gearbox and wheelset into ``J_eqv``.
    """

    r_s: float
    r_r: float
    l_s: float
    l_r: float
    l_m: float
    n_p: int

    def __post_init__(self) -> None:
        owner = "MotorParams"
        for name in ("r_s", "r_r", "l_s", "l_r", "l_m"):
            check_positive(owner, name, getattr(self, name))
        if not isinstance(self.n_p, (int, np.integer)) or isinstance(self.n_p, bool) or self.n_p < 1:
            raise ValueError(f"{owner}.n_p must be an integer >= 1, got {self.n_p!r}")
        if self.l_m**2 >= self.l_s * self.l_r:
            raise ValueError(
                f"{owner}: l_m**2 must be < l_s*l_r (leakage coefficient sigma in (0, 1)), got "
                f"l_m={self.l_m}, l_s={self.l_s}, l_r={self.l_r}"
            )

    @classmethod
    def paper(cls) -> MotorParams:
        """Table 2 of the paper, verbatim."""
        return cls(r_s=1.54, r_r=1.294, l_s=0.1004, l_r=0.0969, l_m=0.0915, n_p=3)

    @property
    def sigma(self) -> float:
        """Leakage coefficient, eq. (12)."""
        return 1.0 - self.l_m**2 / (self.l_s * self.l_r)

    @property
    def torque_constant(self) -> float:
        """``3/2 n_p L_m / L_r`` [N m / (Wb A)]."""
        return 1.5 * self.n_p * self.l_m / self.l_r

    @property
    def rotor_time_constant(self) -> float:
        """``L_r / R_r`` [s]."""
        return self.l_r / self.r_r

    def pack(self, j_eqv: float, c_v: float) -> np.ndarray:
        """The packed motor block for the kernels, with the mechanical constants ``j_eqv`` and ``c_v``."""
        check_positive("MotorParams.pack", "j_eqv", j_eqv)
        check_nonnegative("MotorParams.pack", "c_v", c_v)
        m = np.zeros(MOTOR_BLOCK_SIZE)
        s = self.sigma
        m[M_RS], m[M_RR], m[M_LS], m[M_LR], m[M_LM] = self.r_s, self.r_r, self.l_s, self.l_r, self.l_m
        m[M_NP], m[M_J], m[M_CV], m[M_SIGMA] = self.n_p, j_eqv, c_v, s
        # Coefficients of eqs (6)-(9).
        m[M_CA] = self.r_s / (s * self.l_s) + self.l_m**2 * self.r_r / (s * self.l_s * self.l_r**2)
        m[M_CFR] = self.l_m * self.r_r / (s * self.l_s * self.l_r**2)
        m[M_CFW] = self.l_m / (s * self.l_s * self.l_r)
        m[M_CU] = 1.0 / (s * self.l_s)
        m[M_CRI] = self.r_r * self.l_m / self.l_r
        m[M_CRR] = self.r_r / self.l_r
        m[M_KT] = self.torque_constant
        return m


# ----------------------------------------------------------------------------------------------------
# Compiled kernels (pure: state, input, parameters in; derivative out).
# ----------------------------------------------------------------------------------------------------


@nb.njit(cache=True, fastmath=False, inline="always")
def motor_rhs_kernel(i_a, i_b, psi_a, psi_b, w, u_a, u_b, t_load, m, out, o):
    """Write d/dt [i_sa, i_sb, psi_ra, psi_rb, omega_m] into ``out[o:o+5]``. Eqs (6)-(10)."""
    we = m[M_NP] * w
    out[o + 0] = -m[M_CA] * i_a + m[M_CFR] * psi_a + m[M_CFW] * we * psi_b + m[M_CU] * u_a  # (6)
    out[o + 1] = -m[M_CA] * i_b - m[M_CFW] * we * psi_a + m[M_CFR] * psi_b + m[M_CU] * u_b  # (7)
    out[o + 2] = m[M_CRI] * i_a - m[M_CRR] * psi_a - we * psi_b  # (8)
    out[o + 3] = m[M_CRI] * i_b + we * psi_a - m[M_CRR] * psi_b  # (9)
    te = m[M_KT] * (psi_a * i_b - psi_b * i_a)
    out[o + 4] = (te - m[M_CV] * w - t_load) / m[M_J]  # (10), (15) with the 3/2 torque constant


@nb.njit(cache=True)
def motor_jacobian_kernel(x, m, jac):
    """Analytic Jacobian of ``motor_rhs_kernel`` w.r.t. [i_sa, i_sb, psi_ra, psi_rb, omega_m, T_L].

    ``jac`` is (5, 6): the last column is d(dx/dt)/dT_L.
    """
    i_a, i_b, psi_a, psi_b, w = x[0], x[1], x[2], x[3], x[4]
    n_p = m[M_NP]
    we = n_p * w
    jac[:, :] = 0.0
    jac[0, 0] = -m[M_CA]
    jac[0, 2] = m[M_CFR]
    jac[0, 3] = m[M_CFW] * we
    jac[0, 4] = m[M_CFW] * n_p * psi_b
    jac[1, 1] = -m[M_CA]
    jac[1, 2] = -m[M_CFW] * we
    jac[1, 3] = m[M_CFR]
    jac[1, 4] = -m[M_CFW] * n_p * psi_a
    jac[2, 0] = m[M_CRI]
    jac[2, 2] = -m[M_CRR]
    jac[2, 3] = -we
    jac[2, 4] = -n_p * psi_b
    jac[3, 1] = m[M_CRI]
    jac[3, 2] = we
    jac[3, 3] = -m[M_CRR]
    jac[3, 4] = n_p * psi_a
    kj = m[M_KT] / m[M_J]
    jac[4, 0] = -kj * psi_b
    jac[4, 1] = kj * psi_a
    jac[4, 2] = kj * i_b
    jac[4, 3] = -kj * i_a
    jac[4, 4] = -m[M_CV] / m[M_J]
    jac[4, 5] = -1.0 / m[M_J]


# ----------------------------------------------------------------------------------------------------
# Python API (numpy in, numpy out).
# ----------------------------------------------------------------------------------------------------


def _block(params: MotorParams, j_eqv: float, c_v: float) -> np.ndarray:
    return params.pack(j_eqv, c_v)


def derivative(x, u_ab, load_torque: float, params: MotorParams, j_eqv: float = 0.07,
               c_v: float = 0.015) -> np.ndarray:
    """dx/dt for ``x = [i_sa, i_sb, psi_ra, psi_rb, omega_m]``, eqs (6)-(10).

    ``j_eqv`` [kg m^2] and ``c_v`` [N m s/rad] default to the paper's Table 2.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u_ab, dtype=float)
    if x.shape != (5,) or u.shape != (2,):
        raise ValueError(f"derivative: x must have shape (5,) and u_ab shape (2,), got {x.shape}, {u.shape}")
    out = np.empty(5)
    motor_rhs_kernel(x[0], x[1], x[2], x[3], x[4], u[0], u[1], float(load_torque),
                     _block(params, j_eqv, c_v), out, 0)
    return out


def electromagnetic_torque(x, params: MotorParams) -> np.ndarray | float:
    """Air-gap torque [N m] for one state ``(5,)`` (or ``(..., >=4)`` batch of states)."""
    x = np.asarray(x, dtype=float)
    return params.torque_constant * (x[..., 2] * x[..., 1] - x[..., 3] * x[..., 0])


def jacobian(x, params: MotorParams, j_eqv: float = 0.07, c_v: float = 0.015) -> np.ndarray:
    """Analytic Jacobian ``(5, 6)`` of :func:`derivative` w.r.t. ``[x, T_L]``."""
    x = np.asarray(x, dtype=float)
    if x.shape != (5,):
        raise ValueError(f"jacobian: x must have shape (5,), got {x.shape}")
    jac = np.empty((5, 6))
    motor_jacobian_kernel(x, _block(params, j_eqv, c_v), jac)
    return jac


def steady_state_torque(params: MotorParams, u_peak: float, f_supply: float, omega_m: float) -> float:
    """Steady-state torque [N m] from the T-equivalent circuit (phasors, amplitude-invariant peak values).

    An independent closed form, used by the tests to check the time-domain model.
    """
    ws = 2.0 * np.pi * f_supply
    slip = (ws - params.n_p * omega_m) / ws
    if slip == 0.0:
        return 0.0
    zs = params.r_s + 1j * ws * (params.l_s - params.l_m)
    zm = 1j * ws * params.l_m
    zr = params.r_r / slip + 1j * ws * (params.l_r - params.l_m)
    i_s = u_peak / (zs + zm * zr / (zm + zr))
    i_r = i_s * zm / (zm + zr)
    return float(1.5 * params.n_p * abs(i_r) ** 2 * params.r_r / (slip * ws))
