"""The traction plant: motor + rigid drivetrain + Polach contact + vehicle, and its compiled integrator.

Plant state ``X = [i_sa, i_sb, psi_ra, psi_rb, omega_m, V, s]`` (currents [A], rotor fluxes [Wb], motor
speed [rad/s], vehicle speed [m/s], position [m]).

Integration. The stator voltage is held constant over each drive sample (the inverter's average model),
and the plant is advanced over the sample with classical RK4 substeps. The creep dynamics is stiff: near
zero creepage the wheel-slip mode has the eigenvalue

    lambda = (dF/dxi / V_ref) * (2 r^2 / J_wheel + 2 / M)        (2/M only with a dynamic vehicle)

with ``dF/dxi = 2 F_N / pi (k_A + k_S) eps_coefficient`` (independent of mu). At the paper's inertia and
15 m/s this is about 3,500 1/s (0.3 ms), and it grows as 1/V towards standstill. The number of substeps
of each sample is therefore ``max(ceil(T_s / h_max), ceil(T_s lambda / STABILITY))`` with lambda
evaluated at the start of the sample: ``h_max`` (``PlantParams.substep``) bounds the error of the
electrical dynamics, the second term keeps ``|lambda h|`` at most ``STABILITY`` = 1.0, well inside RK4's
stability interval (2.78) on the negative real axis. Accuracy against scipy's DOP853 at rtol 1e-10 is a
test (tests/physics/test_integration.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numba as nb
import numpy as np

from railgym._validation import check_positive, check_range, from_mapping
from railgym.physics.contact import C_B, C_D, C_KA, C_KS, C_MU0, ContactParams, creepage_kernel, polach_kernel
from railgym.physics.drivetrain import DrivetrainParams
from railgym.physics.motor import M_KT, MOTOR_BLOCK_SIZE, MotorParams, motor_rhs_kernel
from railgym.physics.rail import rail_lookup_kernel
from railgym.physics.vehicle import DAVIS_SMOOTHING_SPEED, GRAVITY, VehicleParams

# State indices.
X_IA, X_IB, X_PA, X_PB, X_W, X_V, X_S = 0, 1, 2, 3, 4, 5, 6
STATE_SIZE = 7
STATE_NAMES = ("i_sa", "i_sb", "psi_ra", "psi_rb", "omega_m", "v", "s")

#: Entries of the packed plant vector after the motor block (``PlantParams.pack``).
PLANT_FIELDS = ("n_i", "r", "j_wheel", "f_n", "eps_coefficient", "v_reg",
                "dynamic", "mass", "davis_a", "davis_b", "davis_c", "grade_accel", "substep")
(P_NI, P_R, P_JW, P_FN, P_EPS, P_VREG,
 P_DYN, P_MASS, P_DA, P_DB, P_DC, P_GF, P_HMAX) = range(MOTOR_BLOCK_SIZE, MOTOR_BLOCK_SIZE + len(PLANT_FIELDS))
PLANT_VECTOR_SIZE = MOTOR_BLOCK_SIZE + len(PLANT_FIELDS)
STABILITY = 1.0  # max |lambda h| of the creep mode per RK4 substep
RAIL_AXIS_TIME = 0  # RailTables.axis: 0 keys the schedule on time, 1 on position

#: The integrator's work integrals per wheel: adhesion impulse [N s], frictional work (wear) [J].
WORK_FIELDS = ("impulse", "wear")
W_IMPULSE, W_WEAR = range(len(WORK_FIELDS))

#: Outputs of plant_outputs_kernel.
OUTPUT_FIELDS = ("f_a", "creepage", "slip_speed", "t_l", "t_e")
O_F, O_XI, O_SLIP, O_TL, O_TE = range(len(OUTPUT_FIELDS))
OUTPUT_SIZE = len(OUTPUT_FIELDS)

#: Rows of the integrator's scratch buffer (``plant_advance_kernel``).
SCRATCH_ROWS = 6
_K1, _K2, _K3, _K4, _XS, _COND = range(SCRATCH_ROWS)


class RailTables(NamedTuple):
    """One axle's rail schedule as the kernels read it (a numba-compiled named tuple).

    ``starts`` (S,) segment starts [s or m] (``+inf`` padded), ``table`` (S, 5) Polach conditions
    (``railgym.physics.contact.C_*`` columns), ``transition`` the blend length [s or m], ``axis`` 0 for
    time, 1 for position.
    """

    starts: np.ndarray
    table: np.ndarray
    transition: float
    axis: int


def rail_tables(schedule) -> RailTables:
    """The kernels' view of a :class:`railgym.physics.rail.RailSchedule`."""
    starts, table = schedule.packed()
    return RailTables(starts, table, float(schedule.transition), int(schedule.axis_code))


@dataclass(frozen=True, kw_only=True)
class PlantParams:
    """Everything the plant needs, SI units. Accepts the component dataclasses or dicts of their fields.

    ``substep`` [s] is the largest RK4 substep (the integrator may take smaller ones, see the module doc).
    """

    motor: MotorParams = field(default_factory=MotorParams.paper)
    drivetrain: DrivetrainParams = field(default_factory=DrivetrainParams.paper)
    contact: ContactParams = field(default_factory=ContactParams.paper)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    substep: float = 1e-4

    def __post_init__(self) -> None:
        object.__setattr__(self, "motor", from_mapping(MotorParams, self.motor, "PlantParams.motor"))
        object.__setattr__(self, "drivetrain",
                           from_mapping(DrivetrainParams, self.drivetrain, "PlantParams.drivetrain"))
        object.__setattr__(self, "contact", from_mapping(ContactParams, self.contact, "PlantParams.contact"))
        object.__setattr__(self, "vehicle", from_mapping(VehicleParams, self.vehicle, "PlantParams.vehicle"))
        check_positive("PlantParams", "substep", self.substep)
        check_range("PlantParams", "substep", self.substep, 1e-7, 1e-2)

    def pack(self) -> np.ndarray:
        p = np.zeros(PLANT_VECTOR_SIZE)
        d, c, v = self.drivetrain, self.contact, self.vehicle
        p[:MOTOR_BLOCK_SIZE] = self.motor.pack(d.j_eqv, d.c_v)
        p[P_NI], p[P_R], p[P_JW] = d.n_i, d.r, d.j_wheel
        p[P_FN], p[P_EPS], p[P_VREG] = c.f_n, c.eps_coefficient, c.v_reg
        p[P_DYN] = 1.0 if v.dynamic else 0.0
        p[P_MASS], p[P_DA], p[P_DB], p[P_DC] = v.mass, v.davis_a, v.davis_b, v.davis_c
        p[P_GF] = GRAVITY * math.sin(v.grade)
        p[P_HMAX] = self.substep
        return p

    def initial_state(self, speed: float | None = None, flux: float = 0.0, creepage: float = 0.0) -> np.ndarray:
        """A state at vehicle speed ``speed`` (default: the vehicle's), wheel creepage ``creepage``, and a
        rotor flux of ``flux`` [Wb] on the alpha axis with its magnetising current (no torque)."""
        v = self.vehicle.speed if speed is None else float(speed)
        x = np.zeros(STATE_SIZE)
        vref = max(abs(v), self.contact.v_reg)
        x[X_W] = (v + creepage * vref) * self.drivetrain.n_i / self.drivetrain.r
        x[X_V] = v
        x[X_PA] = flux
        x[X_IA] = flux / self.motor.l_m
        return x


# ----------------------------------------------------------------------------------------------------
# Kernels.
# ----------------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def rail_condition_kernel(t, x, rail, cond):
    """The rail condition at time ``t`` or at the position of state ``x`` (by ``rail.axis``) into ``cond``."""
    key = t if rail.axis == RAIL_AXIS_TIME else x[X_S]
    rail_lookup_kernel(rail.starts, rail.table, rail.transition, key, cond)


@nb.njit(cache=True, inline="always")
def contact_force_kernel(x, p, cond):
    """(F_a per wheel [N], creepage, slip speed omega_w r - V [m/s]) for plant state ``x``."""
    ws = x[X_W] / p[P_NI] * p[P_R]
    xi, vref = creepage_kernel(ws, x[X_V], p[P_VREG])
    f = polach_kernel(xi, abs(xi) * vref, p[P_FN], p[P_EPS], cond[C_MU0], cond[C_KA], cond[C_KS], cond[C_D],
                      cond[C_B])
    return f, xi, ws - x[X_V]


@nb.njit(cache=True, inline="always")
def plant_rhs_kernel(t, x, u, p, rail, cond, out):
    """dX/dt into ``out`` for the held voltage ``u`` (2,); returns (F_a, slip speed) for the work integrals."""
    rail_condition_kernel(t, x, rail, cond)
    return plant_rhs_at_kernel(x, u, p, cond, out)


@nb.njit(cache=True, inline="always")
def plant_rhs_at_kernel(x, u, p, cond, out):
    """``plant_rhs_kernel`` at the rail condition ``cond`` (already looked up)."""
    f, xi, slip = contact_force_kernel(x, p, cond)
    t_load = 2.0 * p[P_R] * f / p[P_NI]  # (18)
    motor_rhs_kernel(x[X_IA], x[X_IB], x[X_PA], x[X_PB], x[X_W], u[0], u[1], t_load, p, out, 0)
    v = x[X_V]
    if p[P_DYN] > 0.5:
        res = (p[P_DA] * math.tanh(v / DAVIS_SMOOTHING_SPEED) + p[P_DB] * v + p[P_DC] * v * abs(v))
        out[X_V] = (2.0 * f - res) / p[P_MASS] - p[P_GF]
    else:
        out[X_V] = 0.0
    out[X_S] = v
    return f, slip


@nb.njit(cache=True)
def creep_eigenvalue_kernel(x, p, cond):
    """Magnitude of the linearised wheel-slip eigenvalue at zero creepage [1/s] (see module doc)."""
    vref = max(abs(x[X_V]), p[P_VREG])
    k0 = 2.0 * p[P_FN] / math.pi * (cond[C_KA] + cond[C_KS]) * p[P_EPS]
    inv_m = 2.0 * p[P_R] ** 2 / p[P_JW]
    if p[P_DYN] > 0.5:
        inv_m += 2.0 / p[P_MASS]
    return k0 / vref * inv_m


@nb.njit(cache=True)
def plant_advance_kernel(t, x, u, dt, p, rail, work, scratch):
    """Advance ``x`` in place over ``dt`` with the voltage ``u`` (2,) held; returns the number of RK4 substeps.

    ``work[W_IMPULSE] += integral F_a dt`` [N s], ``work[W_WEAR] += integral F_a (omega_w r - V) dt`` [J]
    (per wheel). ``scratch`` is a (SCRATCH_ROWS, STATE_SIZE) float array (k1..k4, stage state, condition).
    """
    cond = scratch[_COND]
    rail_condition_kernel(t, x, rail, cond)
    lam = creep_eigenvalue_kernel(x, p, cond)
    n = int(math.ceil(dt / p[P_HMAX] - 1e-9))
    n_stab = int(math.ceil(dt * lam / STABILITY - 1e-9))
    if n_stab > n:
        n = n_stab
    if n < 1:
        n = 1
    h = dt / n
    k1, k2, k3, k4, xs = scratch[_K1], scratch[_K2], scratch[_K3], scratch[_K4], scratch[_XS]
    ns = x.shape[0]
    by_position = rail.axis != RAIL_AXIS_TIME
    for step in range(n):
        # The RHS depends on t only through a time-axis rail lookup. Hold that condition over the substep at
        # its midpoint: a stage at t + h exactly on a schedule change (e.g. a sample boundary) would
        # otherwise apply the next segment's condition to the preceding substep (an O(h) error).
        # On the time axis the four stages share that condition: one lookup per substep.
        tm = t + (step + 0.5) * h
        rail_condition_kernel(tm, x, rail, cond)
        f1, s1 = plant_rhs_at_kernel(x, u, p, cond, k1)
        for i in range(ns):
            xs[i] = x[i] + 0.5 * h * k1[i]
        if by_position:
            rail_condition_kernel(tm, xs, rail, cond)
        f2, s2 = plant_rhs_at_kernel(xs, u, p, cond, k2)
        for i in range(ns):
            xs[i] = x[i] + 0.5 * h * k2[i]
        if by_position:
            rail_condition_kernel(tm, xs, rail, cond)
        f3, s3 = plant_rhs_at_kernel(xs, u, p, cond, k3)
        for i in range(ns):
            xs[i] = x[i] + h * k3[i]
        if by_position:
            rail_condition_kernel(tm, xs, rail, cond)
        f4, s4 = plant_rhs_at_kernel(xs, u, p, cond, k4)
        for i in range(ns):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        work[W_IMPULSE] += h / 6.0 * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
        work[W_WEAR] += h / 6.0 * (f1 * s1 + 2.0 * f2 * s2 + 2.0 * f3 * s3 + f4 * s4)
    return n


@nb.njit(cache=True)
def plant_outputs_kernel(t, x, p, rail, cond, out):
    """Outputs (``OUTPUT_FIELDS``) at state ``x``: F_a per wheel, creepage, slip speed, T_L, T_e; writes the
    rail condition at ``t`` into ``cond`` too."""
    rail_condition_kernel(t, x, rail, cond)
    f, xi, slip = contact_force_kernel(x, p, cond)
    out[O_F] = f
    out[O_XI] = xi
    out[O_SLIP] = slip
    out[O_TL] = 2.0 * p[P_R] * f / p[P_NI]
    out[O_TE] = p[M_KT] * (x[X_PA] * x[X_IB] - x[X_PB] * x[X_IA])


