"""The estimators' six-state motor model, discretised over one sample with the voltage held.

State ``x = [i_sa, i_sb, psi_ra, psi_rb, omega_m, T_L]`` (A, A, Wb, Wb, rad/s, N m), paper eq. (1); input
``u = [u_sa, u_sb]`` [V], eq. (3), held constant over the sample ``[t_k, t_k + T_s]`` exactly as the plant
holds it (``railgym.physics.supply``, ``railgym.physics.drive``); measurement ``z = [i_sa, i_sb]``, eq. (2).

Continuous model. Eqs (6)-(10) through ``railgym.physics.motor.motor_rhs_kernel`` with ``t_load = x[5]``,
so the filters and the plant share one motor kernel (same 3/2 torque constant in the speed equation, see
``railgym.physics.motor``), and

    dT_L/dt = 0                                                            (11), corrected

The paper prints ``dT_L/dt = 1`` in eq. (11) and a 1 in the last diagonal entry of ``A_e`` in eq. (13)
(which would mean ``dT_L/dt = T_L``). Both are misprints: the load torque is modelled as a random walk,
``dT_L/dt = 0`` plus the process noise ``w_6`` (Q[5, 5] is the only thing that lets T_L move).

The printed ``A_e(x) x + B_e u`` of eq. (13) is a quasi-linear factorisation of eqs (6)-(10): the model
below equals it exactly (with ``A_e[5, 5] = 0``), but its Jacobian is *not* ``A_e(x)``: differentiating
``A_e(x) x`` adds ``d/d omega_m`` terms in the current and flux rows and ``d/d psi`` terms in the speed row
(tests/estimation/test_model.py checks both statements).

Discretisation (``disc``; ``DISCRETISATIONS`` maps names to codes):

* ``"euler"`` (0): one forward-Euler step, ``x+ = x + T_s g(x, u)``, ``F = I + T_s A(x)`` with
  ``A = dg/dx``: the paper's choice. At 1 ms it is not the continuous motor (the 50 Hz electrical mode
  is amplified by ``|1 + j omega_e T_s| > 1``): against the continuous plant an EKF predicting with it
  is biased by tens of N m in T_L (docs/design.md, "Discretisation"; the measured figure is in the tests).
* ``"rk4"`` (1, the default): one classical RK4 step over ``T_s`` with ``u`` held. Its Jacobian is
  the exact derivative of the RK4 map (not ``expm`` or ``I + A T_s``): with stage states ``X_i`` and
  stage slopes ``k_i = g(X_i)``,

      dk_1 = A(x),  dk_2 = A(X_2)(I + T_s/2 dk_1),  dk_3 = A(X_3)(I + T_s/2 dk_2),
      dk_4 = A(X_4)(I + T_s dk_3),  F = I + T_s/6 (dk_1 + 2 dk_2 + 2 dk_3 + dk_4),

  checked against central finite differences in the tests.
* ``"rk4x2"``, ``"rk4x4"``, ``"rk4x16"`` (kernel code k = 2, 4, 16; any k >= 1 works in the kernels):
  k RK4 substeps of ``T_s / k``, the Jacobian the product of the substeps'. On the paper preset one RK4
  step over 1 ms leaves the EKF's T_L 0.024 N m above the time-averaged true load torque; two substeps
  0.002 N m, four 0.0003 N m (tests/estimation/test_convergence.py), at 1.8x and 3.4x the cost per step.
* ``"adaptive"`` (-1): k chosen per prediction from the predicted state's speed, the fewest substeps with
  ``n_p |omega_m| T_s / k <= ADAPTIVE_MAX_ANGLE`` (0.3 rad; at most 16). The RK4 error of the rotating
  current and flux grows with the electrical angle turned in one step; below 0.3 rad per substep the load
  torque is within 0.05 % of the rated torque of the 16-substep prediction at every speed
  (``python benchmarks/bench_env.py --estimator-bias``), and at low speed it costs what ``"rk4"`` costs.
  The Jacobian is the exact derivative of the map at the count ``x`` selects.

``m`` is the packed motor block (``MotorParams.pack(j_eqv, c_v)``); any longer vector that starts with
it (the plant's packed vector) works too, since the kernels read only the block's indices.

The kernels take a ``work`` array of shape ``(MODEL_WORK_ROWS, 6)`` so that they allocate nothing.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from railgym.estimation._linalg import matmul_kernel
from railgym.physics.motor import (
    M_CA,
    M_CFR,
    M_CFW,
    M_CRI,
    M_CRR,
    M_CV,
    M_J,
    M_KT,
    M_NP,
    MOTOR_BLOCK_SIZE,
    MotorParams,
    motor_jacobian_kernel,
    motor_rhs_kernel,
)

N_X = 6  # states
N_Z = 2  # measurements
STATE_NAMES = ("i_sa", "i_sb", "psi_ra", "psi_rb", "omega_m", "T_L")
STATE_UNITS = ("A", "A", "Wb", "Wb", "rad/s", "N m")

DISC_EULER, DISC_RK4, DISC_ADAPTIVE = 0, 1, -1
# Kernel code k >= 1 means k RK4 substeps of ts / k (with u held), -1 the adaptive count; the names offered:
DISCRETISATIONS = {"euler": DISC_EULER, "rk4": DISC_RK4, "rk4x2": 2, "rk4x4": 4, "rk4x16": 16,
                   "adaptive": DISC_ADAPTIVE}
# "adaptive": the fewest RK4 substeps that keep the electrical rotation of one substep,
# n_p |omega_m| T_s / k, at or below ADAPTIVE_MAX_ANGLE [rad] (at most ADAPTIVE_MAX_SUBSTEPS; a non-finite
# speed takes the most).
ADAPTIVE_MAX_ANGLE = 0.3
ADAPTIVE_MAX_SUBSTEPS = 16

# Rows of the model work array: k1..k4, stage state, substep state; A (6 rows); D (6); T (6);
# substep Jacobian (6); product scratch (6).
_W_K1, _W_K2, _W_K3, _W_K4, _W_XS, _W_XI = 0, 1, 2, 3, 4, 5
_W_A, _W_D, _W_T, _W_FS, _W_FT = 6, 12, 18, 24, 30
MODEL_WORK_ROWS = 36


# ----------------------------------------------------------------------------------------------------
# Kernels.
# ----------------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def model_rhs_kernel(x, u_a, u_b, m, out):
    """Continuous d/dt of the six states into ``out[0:6]``: eqs (6)-(10) with ``T_L = x[5]``, and
    ``dT_L/dt = 0`` (eq. 11 corrected)."""
    motor_rhs_kernel(x[0], x[1], x[2], x[3], x[4], u_a, u_b, x[5], m, out, 0)
    out[5] = 0.0


@nb.njit(cache=True)
def model_jacobian_kernel(x, m, a):
    """Continuous Jacobian ``A = dg/dx`` (6, 6) into ``a`` (the last row is zero: dT_L/dt = 0)."""
    motor_jacobian_kernel(x, m, a[0:5])
    for j in range(N_X):
        a[5, j] = 0.0


@nb.njit(cache=True)
def _rk4(x, u_a, u_b, m, h, out, work):
    """One classical RK4 step of ``h`` (``out`` must not alias ``x``)."""
    k1, k2, k3, k4, xs = work[_W_K1], work[_W_K2], work[_W_K3], work[_W_K4], work[_W_XS]
    model_rhs_kernel(x, u_a, u_b, m, k1)
    h2 = 0.5 * h
    for i in range(N_X):
        xs[i] = x[i] + h2 * k1[i]
    model_rhs_kernel(xs, u_a, u_b, m, k2)
    for i in range(N_X):
        xs[i] = x[i] + h2 * k2[i]
    model_rhs_kernel(xs, u_a, u_b, m, k3)
    for i in range(N_X):
        xs[i] = x[i] + h * k3[i]
    model_rhs_kernel(xs, u_a, u_b, m, k4)
    h6 = h / 6.0
    for i in range(N_X):
        out[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@nb.njit(cache=True, inline="always")
def substeps_kernel(x, m, ts, disc):
    """The number of RK4 substeps a code asks for at state ``x`` (0: euler)."""
    if disc >= 0:
        return disc
    angle = m[M_NP] * abs(x[4]) * ts
    if not angle < ADAPTIVE_MAX_SUBSTEPS * ADAPTIVE_MAX_ANGLE:  # also NaN
        return ADAPTIVE_MAX_SUBSTEPS
    k = int(np.ceil(angle / ADAPTIVE_MAX_ANGLE))
    return k if k > 1 else 1


@nb.njit(cache=True)
def model_step_kernel(x, u_a, u_b, m, ts, disc, out, work):
    """Discrete transition ``out = f(x, u)`` over ``ts`` with ``u`` held (``disc``: 0 euler, k >= 1: k
    RK4 substeps, -1: adaptive). ``out`` must not alias ``x``."""
    disc = substeps_kernel(x, m, ts, disc)
    if disc == DISC_EULER:
        k1 = work[_W_K1]
        model_rhs_kernel(x, u_a, u_b, m, k1)
        for i in range(N_X):
            out[i] = x[i] + ts * k1[i]
        return
    if disc == 1:
        _rk4(x, u_a, u_b, m, ts, out, work)
        return
    h = ts / disc
    xi = work[_W_XI]
    for i in range(N_X):
        xi[i] = x[i]
    for _ in range(disc):
        _rk4(xi, u_a, u_b, m, h, out, work)
        for i in range(N_X):
            xi[i] = out[i]


@nb.njit(cache=True, inline="always")
def _stage_jacobian(xs, m, coef, d):
    """``d <- A(xs) (I + coef d) = A + coef A d`` in place, with A's 22 non-zeros as scalars.

    The same entries as ``motor_jacobian_kernel`` (the finite-difference test of the discrete Jacobian
    checks both); written out because the stage products are most of the EKF's cost. Row 5 of A, and so
    of every stage derivative ``d``, is zero (dT_L/dt = 0).
    """
    n_p = m[M_NP]
    we = n_p * xs[4]
    cfw = m[M_CFW]
    ca, cfr, cri, crr = m[M_CA], m[M_CFR], m[M_CRI], m[M_CRR]
    kj = m[M_KT] / m[M_J]
    a03 = cfw * we
    a04 = cfw * n_p * xs[3]
    a14 = -cfw * n_p * xs[2]
    a24 = -n_p * xs[3]
    a34 = n_p * xs[2]
    a40, a41, a42, a43 = -kj * xs[3], kj * xs[2], kj * xs[1], -kj * xs[0]
    a44 = -m[M_CV] / m[M_J]
    a45 = -1.0 / m[M_J]
    for j in range(N_X):
        d0, d1, d2, d3, d4 = d[0, j], d[1, j], d[2, j], d[3, j], d[4, j]
        n0 = -ca * d0 + cfr * d2 + a03 * d3 + a04 * d4
        n1 = -ca * d1 - a03 * d2 + cfr * d3 + a14 * d4
        n2 = cri * d0 - crr * d2 - we * d3 + a24 * d4
        n3 = cri * d1 + we * d2 - crr * d3 + a34 * d4
        n4 = a40 * d0 + a41 * d1 + a42 * d2 + a43 * d3 + a44 * d4
        d[0, j] = coef * n0
        d[1, j] = coef * n1
        d[2, j] = coef * n2
        d[3, j] = coef * n3
        d[4, j] = coef * n4
    # + A itself (column by column).
    d[0, 0] -= ca
    d[2, 0] += cri
    d[4, 0] += a40
    d[1, 1] -= ca
    d[3, 1] += cri
    d[4, 1] += a41
    d[0, 2] += cfr
    d[1, 2] -= a03
    d[2, 2] -= crr
    d[3, 2] += we
    d[4, 2] += a42
    d[0, 3] += a03
    d[1, 3] += cfr
    d[2, 3] -= we
    d[3, 3] -= crr
    d[4, 3] += a43
    d[0, 4] += a04
    d[1, 4] += a14
    d[2, 4] += a24
    d[3, 4] += a34
    d[4, 4] += a44
    d[4, 5] += a45


@nb.njit(cache=True, inline="always")
def _jacobian_stage(x, k_prev, c, w, u_a, u_b, m, xs, k, d, f_jac):
    """One RK4 stage of the map and its Jacobian: ``xs = x + c k_prev``, ``k = g(xs)``, ``d <- A(xs)(I + c d)``,
    ``f_jac += w d``."""
    for i in range(N_X):
        xs[i] = x[i] + c * k_prev[i]
    model_rhs_kernel(xs, u_a, u_b, m, k)
    _stage_jacobian(xs, m, c, d)
    for i in range(N_X):
        for j in range(N_X):
            f_jac[i, j] += w * d[i, j]


@nb.njit(cache=True)
def _rk4_jacobian(x, u_a, u_b, m, h, out, f_jac, work):
    """One RK4 step of ``h`` and the exact Jacobian of that map (``out`` must not alias ``x``)."""
    k1, k2, k3, k4, xs = work[_W_K1], work[_W_K2], work[_W_K3], work[_W_K4], work[_W_XS]
    a = work[_W_A:_W_A + N_X]
    d = work[_W_D:_W_D + N_X]
    model_rhs_kernel(x, u_a, u_b, m, k1)
    model_jacobian_kernel(x, m, a)
    h2 = 0.5 * h
    h6 = h / 6.0
    # Stage 1: dk1 = A(x).
    for i in range(N_X):
        for j in range(N_X):
            d[i, j] = a[i, j]
            f_jac[i, j] = h6 * a[i, j]
        f_jac[i, i] += 1.0
    _jacobian_stage(x, k1, h2, 2.0 * h6, u_a, u_b, m, xs, k2, d, f_jac)  # stage 2
    _jacobian_stage(x, k2, h2, 2.0 * h6, u_a, u_b, m, xs, k3, d, f_jac)  # stage 3
    _jacobian_stage(x, k3, h, h6, u_a, u_b, m, xs, k4, d, f_jac)  # stage 4
    for i in range(N_X):
        out[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@nb.njit(cache=True)
def model_step_jacobian_kernel(x, u_a, u_b, m, ts, disc, out, f_jac, work):
    """``out = f(x, u)`` and ``f_jac = df/dx`` (6, 6), the exact derivative of the discrete map (for k
    substeps the product of the substeps' Jacobians; -1: adaptive, the count fixed by ``x``, so ``f_jac`` is
    the exact derivative wherever the count does not change). ``out`` must not alias ``x``."""
    disc = substeps_kernel(x, m, ts, disc)
    if disc == DISC_EULER:
        k1 = work[_W_K1]
        a = work[_W_A:_W_A + N_X]
        model_rhs_kernel(x, u_a, u_b, m, k1)
        model_jacobian_kernel(x, m, a)
        for i in range(N_X):
            out[i] = x[i] + ts * k1[i]
            for j in range(N_X):
                f_jac[i, j] = ts * a[i, j]
            f_jac[i, i] += 1.0
        return
    if disc == 1:
        _rk4_jacobian(x, u_a, u_b, m, ts, out, f_jac, work)
        return
    h = ts / disc
    xi = work[_W_XI]
    fs = work[_W_FS:_W_FS + N_X]
    ft = work[_W_FT:_W_FT + N_X]
    _rk4_jacobian(x, u_a, u_b, m, h, out, f_jac, work)
    for _ in range(disc - 1):
        for i in range(N_X):
            xi[i] = out[i]
        _rk4_jacobian(xi, u_a, u_b, m, h, out, fs, work)
        matmul_kernel(fs, f_jac, ft, N_X)
        for i in range(N_X):
            for j in range(N_X):
                f_jac[i, j] = ft[i, j]


# ----------------------------------------------------------------------------------------------------
# Python helpers (numpy in, numpy out), used by the tests, the filterpy cross-check and the experiments.
# ----------------------------------------------------------------------------------------------------


def disc_code(discretisation: str, owner: str = "discretisation") -> int:
    """The kernel code of a discretisation name; raises naming the allowed values."""
    if discretisation not in DISCRETISATIONS:
        raise ValueError(f"{owner} must be one of {tuple(DISCRETISATIONS)}, got {discretisation!r}")
    return DISCRETISATIONS[discretisation]


def motor_block(motor: MotorParams | None = None, j_eqv: float | None = None, c_v: float | None = None) -> np.ndarray:
    """The packed motor block, defaults from ``MotorParams.paper()`` and ``DrivetrainParams.paper()``."""
    from railgym.physics.drivetrain import DrivetrainParams

    d = DrivetrainParams.paper()
    motor = MotorParams.paper() if motor is None else motor
    return motor.pack(d.j_eqv if j_eqv is None else float(j_eqv), d.c_v if c_v is None else float(c_v))


def _check_m(m) -> np.ndarray:
    m = np.ascontiguousarray(m, dtype=np.float64)
    if m.ndim != 1 or m.shape[0] < MOTOR_BLOCK_SIZE:
        raise ValueError(f"m must be a packed motor block of >= {MOTOR_BLOCK_SIZE} floats, got shape {m.shape}")
    return m


def _vec(v, n: int, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def continuous_rhs(x, u_ab, m) -> np.ndarray:
    """dx/dt of the six-state model (6,)."""
    x, u, m = _vec(x, N_X, "x"), _vec(u_ab, 2, "u_ab"), _check_m(m)
    out = np.empty(N_X)
    model_rhs_kernel(x, u[0], u[1], m, out)
    return out


def continuous_jacobian(x, m) -> np.ndarray:
    """``A = d(dx/dt)/dx`` (6, 6)."""
    x, m = _vec(x, N_X, "x"), _check_m(m)
    a = np.empty((N_X, N_X))
    model_jacobian_kernel(x, m, a)
    return a


def transition(x, u_ab, m, ts: float, discretisation: str = "rk4") -> np.ndarray:
    """``f(x, u)``: the state one sample of ``ts`` later with ``u_ab`` held."""
    x, u, m = _vec(x, N_X, "x"), _vec(u_ab, 2, "u_ab"), _check_m(m)
    out = np.empty(N_X)
    model_step_kernel(x, u[0], u[1], m, float(ts), disc_code(discretisation), out, np.empty((MODEL_WORK_ROWS, N_X)))
    return out


def transition_jacobian(x, u_ab, m, ts: float, discretisation: str = "rk4") -> tuple[np.ndarray, np.ndarray]:
    """``(f(x, u), df/dx)``: the transition and the exact Jacobian of the discrete map."""
    x, u, m = _vec(x, N_X, "x"), _vec(u_ab, 2, "u_ab"), _check_m(m)
    out = np.empty(N_X)
    f_jac = np.empty((N_X, N_X))
    model_step_jacobian_kernel(x, u[0], u[1], m, float(ts), disc_code(discretisation), out, f_jac,
                               np.empty((MODEL_WORK_ROWS, N_X)))
    return out, f_jac
