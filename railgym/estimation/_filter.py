"""What the EKF and UKF Python classes share: defaults, validation, state, ``step``/``run``/``reset``."""

from __future__ import annotations

import math

import numpy as np

from railgym._validation import check_range, from_mapping
from railgym.estimation.adhesion import AdhesionEstimate, adhesion_force_estimate
from railgym.estimation.model import N_X, N_Z, STATE_NAMES, disc_code
from railgym.physics.drivetrain import DrivetrainParams
from railgym.physics.motor import MotorParams

# The paper's Results section: "Q = diag([3.88e-7 1.00e-12 1.39e-16 1.42e-16 1.85e-10 1.85e-3]) x 0.099,
# R = diag([3.39e-4 3.39e-4]) x 2", obtained by trial and error; per sample of 1 ms. Kept in float64:
# the flux entries (1.4e-17) vanish in float32.
PAPER_Q = np.diag([3.88e-7, 1.00e-12, 1.39e-16, 1.42e-16, 1.85e-10, 1.85e-3]) * 0.099
PAPER_R = np.diag([3.39e-4, 3.39e-4]) * 2.0

# Default start: nothing known (the paper gives no x0 or P0). P0 is a prior wide enough for the paper
# preset's operating range (tens of A, about 1 Wb, 100 rad/s, 100 N m); the speed variance is large so
# the filter can find it from the currents.
DEFAULT_X0 = np.zeros(N_X)
DEFAULT_P0 = np.diag([1.0, 1.0, 1e-2, 1e-2, 1e2, 1e2])

TS_MIN, TS_MAX = 1e-7, 1e-1


def _matrix(value, shape, name: str, owner: str, pd: bool) -> np.ndarray:
    a = np.array(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{owner}.{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}.{name} must be finite")
    if len(shape) == 2:
        scale = max(float(np.max(np.abs(a))), 1e-300)
        if np.max(np.abs(a - a.T)) > 1e-12 * scale:
            raise ValueError(f"{owner}.{name} must be symmetric")
        a = 0.5 * (a + a.T)
        if pd:
            try:
                np.linalg.cholesky(a)
            except np.linalg.LinAlgError:
                raise ValueError(f"{owner}.{name} must be positive definite (its Cholesky factorisation "
                                 f"failed; eigenvalues {np.linalg.eigvalsh(a)})") from None
    return np.ascontiguousarray(a)


class FilterBase:
    """Common Python front end over the compiled step and run kernels of one filter."""

    _owner = "Filter"

    def __init__(self, motor: MotorParams | dict | None = None, *, j_eqv: float | None = None,
                 c_v: float | None = None, Q=None, R=None, ts: float = 1e-3, discretisation: str = "rk4",
                 x0=None, P0=None, health=None, speed_ref: float | None = None):
        o = self._owner
        d = DrivetrainParams.paper()
        self.motor = MotorParams.paper() if motor is None else from_mapping(MotorParams, motor, f"{o}.motor")
        self.j_eqv = d.j_eqv if j_eqv is None else j_eqv
        self.c_v = d.c_v if c_v is None else c_v
        check_range(o, "j_eqv", self.j_eqv, 0.0, math.inf, lo_open=True)
        check_range(o, "c_v", self.c_v, 0.0, math.inf)
        self.j_eqv, self.c_v = float(self.j_eqv), float(self.c_v)
        check_range(o, "ts", ts, TS_MIN, TS_MAX)
        self._ts = float(ts)
        self._disc = disc_code(discretisation, f"{o}.discretisation")
        self.discretisation = discretisation
        self._m = self.motor.pack(self.j_eqv, self.c_v)
        self._Q = _matrix(PAPER_Q if Q is None else Q, (N_X, N_X), "Q", o, pd=True)
        self._R = _matrix(PAPER_R if R is None else R, (N_Z, N_Z), "R", o, pd=True)
        self._x0 = _matrix(DEFAULT_X0 if x0 is None else x0, (N_X,), "x0", o, pd=False)
        self._P0 = _matrix(DEFAULT_P0 if P0 is None else P0, (N_X, N_X), "P0", o, pd=True)
        self._work = self._new_work()
        self._health = None
        if health is not None:
            from railgym.estimation.health import LIMITS_SIZE

            lim = np.array(health, dtype=np.float64)
            if lim.shape != (LIMITS_SIZE,) or not np.all(np.isfinite(lim)):
                raise ValueError(f"{o}.health must be a finite limits array of shape ({LIMITS_SIZE},) "
                                 f"(railgym.estimation.health.default_limits), got shape {lim.shape}")
            self._health = lim
        if speed_ref is not None and not isinstance(speed_ref, (int, float, np.floating, np.integer)):
            raise ValueError(f"{o}.speed_ref must be a number [rad/s] or None, got {speed_ref!r}")
        self.speed_ref = math.nan if speed_ref is None else float(speed_ref)
        self.reset()

    @classmethod
    def from_plant(cls, plant, *, ts: float, **kwargs):
        """A filter whose model is ``plant``'s motor and drivetrain (a ``PlantParams``)."""
        return cls(plant.motor, j_eqv=plant.drivetrain.j_eqv, c_v=plant.drivetrain.c_v, ts=ts, **kwargs)

    # --- subclass hooks ---------------------------------------------------------------------------
    def _new_work(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _step(self, ua: float, ub: float, za: float, zb: float) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def _run(self, u, z, x_hat, p_diag, diag) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    # --- API --------------------------------------------------------------------------------------
    def reset(self, x0=None, P0=None) -> None:
        """Restart from ``x0``, ``P0`` (default: the constructor's), clearing the recovery count."""
        o = self._owner
        if x0 is not None:
            self._x0 = _matrix(x0, (N_X,), "x0", o, pd=False)
        if P0 is not None:
            self._P0 = _matrix(P0, (N_X, N_X), "P0", o, pd=True)
        self._x = self._x0.copy()
        self._P = self._P0.copy()
        self._diag = np.zeros(4)
        self._diag[1] = float(np.trace(self._P))
        self._recoveries = 0
        self._steps = 0
        self._resets = 0
        if self._health is not None:
            from railgym.estimation.health import new_monitor

            self._monitor = new_monitor()

    def step(self, u_ab, z) -> np.ndarray:
        """Predict over one sample with the voltage ``u_ab`` = [u_sa, u_sb] [V] held, then update with the
        currents ``z`` = [i_sa, i_sb] [A] measured at the sample's end; returns the estimate (6,)."""
        ua, ub = self._pair(u_ab, "u_ab")
        za, zb = self._pair(z, "z")
        self._recoveries += self._step(ua, ub, za, zb)
        self._steps += 1
        if self._health is not None:
            from railgym.estimation.health import health_step_kernel

            self._resets += int(health_step_kernel(self._x, self._P, za, zb, self._diag[0], self._monitor,
                                                   self._health, self._P0, self.speed_ref))
        return self._x.copy()

    def run(self, u_seq, z_seq, *, return_covariance: bool = False, return_diagnostics: bool = False,
            return_health: bool = False, speed_ref_seq=None):
        """Filter a recorded sequence in one compiled call, continuing from the current estimate.

        ``u_seq`` (n, 2): the voltage held over each sample; ``z_seq`` (n, 2): the currents measured at
        each sample's end. Returns ``x_hat_seq`` (n, 6); with ``return_covariance`` also the diagonal of
        P per step (n, 6), with ``return_diagnostics`` also the per-step diagnostics (n, 4) (as a tuple,
        in that order). With a health monitor (``health=``): ``return_health`` adds the per-step
        (n, 4) record ``[reset, healthy, windowed NIS, its 95 % verdict]``, and ``speed_ref_seq`` (n,)
        [rad/s] gives the speed reference per step (default: ``speed_ref`` throughout).
        """
        o = self._owner
        u = np.ascontiguousarray(u_seq, dtype=np.float64)
        z = np.ascontiguousarray(z_seq, dtype=np.float64)
        if u.ndim != 2 or u.shape[1] != 2 or z.shape != u.shape or u.shape[0] < 1:
            raise ValueError(f"{o}.run: u_seq and z_seq must both have shape (n, 2) with n >= 1, "
                             f"got {u.shape} and {z.shape}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(z))):
            raise ValueError(f"{o}.run: u_seq and z_seq must be finite")
        n = u.shape[0]
        x_hat = np.empty((n, N_X))
        p_diag = np.empty((n if return_covariance else 0, N_X))
        diag = np.empty((n if return_diagnostics else 0, 4))
        if self._health is None:
            if return_health or speed_ref_seq is not None:
                raise ValueError(f"{o}.run: return_health and speed_ref_seq need a health monitor (health=)")
            self._recoveries += self._run(u, z, x_hat, p_diag, diag)
        else:
            from railgym.estimation._health_run import filter_health_run_kernel

            if speed_ref_seq is None:
                sref = np.full(n, self.speed_ref)
            else:
                sref = np.ascontiguousarray(speed_ref_seq, dtype=np.float64)
                if sref.shape != (n,):
                    raise ValueError(f"{o}.run: speed_ref_seq must have shape ({n},), got {sref.shape}")
            hseq = np.empty((n if return_health else 0, 4))
            rec, resets = filter_health_run_kernel(*self._health_args(), self._x, self._P, u, z, self._m, self._Q,
                                                   self._R, self._ts, self._disc, *self._health_ukf_args(),
                                                   self._monitor, self._health, self._P0, sref, x_hat, p_diag,
                                                   diag, hseq, self._diag)
            self._recoveries += rec
            self._resets += resets
        self._steps += n
        out = (x_hat,)
        if return_covariance:
            out += (p_diag,)
        if return_diagnostics:
            out += (diag,)
        if return_health:
            out += (hseq,)
        return out[0] if len(out) == 1 else out

    def adhesion_force(self, drivetrain: DrivetrainParams | None = None) -> AdhesionEstimate:
        """The adhesion force per wheel from the current T_L estimate, eq. (18), and its standard
        deviation (default drivetrain: ``DrivetrainParams.paper()``)."""
        return adhesion_force_estimate(self._x, self._P, drivetrain)

    def _pair(self, v, name: str) -> tuple[float, float]:
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"{self._owner}.step: {name} must have shape (2,), got {a.shape}")
        a0, a1 = float(a[0]), float(a[1])
        if not (math.isfinite(a0) and math.isfinite(a1)):
            raise ValueError(f"{self._owner}.step: {name} must be finite, got {a}")
        return a0, a1

    @property
    def x(self) -> np.ndarray:
        """The current estimate [i_sa, i_sb, psi_ra, psi_rb, omega_m, T_L] (a copy)."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """The current error covariance (6, 6) (a copy)."""
        return self._P.copy()

    @property
    def Q(self) -> np.ndarray:
        return self._Q.copy()

    @property
    def R(self) -> np.ndarray:
        return self._R.copy()

    @property
    def ts(self) -> float:
        return self._ts

    @property
    def motor_block(self) -> np.ndarray:
        """The packed motor block the kernels use (a copy)."""
        return self._m.copy()

    @property
    def recoveries(self) -> int:
        """Number of steps on which the covariance recovery rule was applied since the last reset."""
        return self._recoveries

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def resets(self) -> int:
        """Number of re-initialisations by the health monitor since the last ``reset()`` (0 without one)."""
        return self._resets

    def _health_args(self) -> tuple:  # pragma: no cover - overridden
        raise NotImplementedError

    def _health_ukf_args(self) -> tuple:
        return (np.zeros(3), False)

    @property
    def diagnostics(self) -> dict[str, float]:
        """The last step's diagnostics: normalised innovation squared, trace(P), whether it recovered,
        log-likelihood of the innovation; with a health monitor also the reset count, the health flag,
        the windowed NIS and its 95 % verdict."""
        d = self._diag
        out = {"nis": float(d[0]), "trace_p": float(d[1]), "recovered": bool(d[2] > 0.5),
               "log_likelihood": float(d[3])}
        if self._health is not None:
            from railgym.estimation.health import MS_HEALTHY, MS_NIS_OK, MS_NIS_WINDOW

            mon = self._monitor
            out.update({"resets": self._resets, "healthy": bool(mon[MS_HEALTHY] > 0.5),
                        "nis_window": float(mon[MS_NIS_WINDOW]), "nis_window_ok": bool(mon[MS_NIS_OK] > 0.5)})
        return out

    @property
    def state_names(self) -> tuple[str, ...]:
        return STATE_NAMES

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(discretisation={self.discretisation!r}, ts={self._ts}, "
                f"steps={self._steps}, recoveries={self._recoveries}, resets={self._resets})")
