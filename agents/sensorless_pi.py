"""Sensorless re-adhesion PI: adhesion-slope seeking on the estimator's outputs only.

The headline baseline. It uses the EKF's motor speed, acceleration and adhesion force (``F_a = n_i T_L /
(2 r)``) and the driver's demand, never the ground speed: the creepage is not observable, so the
controller regulates the *slope of the adhesion curve* ``d mu / d xi``, which is positive left of the peak,
zero at it and negative past it, and which it measures by dithering the torque.

Every control period it runs these stages (each a method, each with its own frozen parameter group):

1. **Slope estimate** (:class:`DitherParams`): a 2 Hz sinusoidal torque dither, a whole number of control
   steps per period; a DFT over the last period of the *differences* of the speed and force estimates
   (a constant vehicle acceleration cancels) gives their phasors, the force's corrected for the EKF's
   first-order lag. Their in-phase ratio times ``|omega_m| / F_N`` is ``d mu / d xi``. Where the contact
   is so stiff that the speed response drowns in noise, a lower bound that noise cannot inflate is used.
   The dither amplitude adapts to a set speed response.
2. **Start ramp** (:class:`RampParams`): an exponential torque ramp from below the very-low-rail peak until
   the creep acceleration shows the contact softening; the torque then backs off to just below the load
   torque. Re-entered when the slope stays far left of the peak.
3. **Slope loop** (:class:`SlopeLoopParams`): integral action in the log domain on the relative slope
   error ``(s - s*) / s*``, faster far left of the peak and steeply negative past it. The set-point ``s*``
   may be changed per env through the state (``state["target"]``, see :mod:`agents.residual`).
4. **Slip recovery** (:class:`RecoveryParams`): a sudden slip (:class:`agents._common.SlipDetector`) or a
   slow drift past the peak (mean acceleration over a dither period) switches to a braking torque until
   the force or load-torque estimate shows the peak crossed on the way back; the torque is then restored
   to a fraction of the peak seen.
5. **Anti-windup** (:class:`AntiWindupParams`): the integrator stays below the demand and the drive's
   torque/power limit (minus the dither) and below what the drive actually delivers,
   ``T_L^ + J_eqv dw/dt``, when the command has run above it for a while (the voltage limit above base
   speed).

The output is ``u = min(cap, u_I + d sin(Omega t))``, negative only while braking in a recovery. The applied
torque is read from the observation (``prev_action``), so a supervising policy that scales the output does
not bias the slip detector. Why each number is what it is, and what was measured while tuning, is in the
documentation's tuning notes (docs/tuning.md).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from agents._common import (
    ACCEL,
    ADHESION,
    DEMAND,
    LOAD_TORQUE,
    OMEGA,
    PREV_ACTION,
    Scales,
    SlipDetector,
    as_batch,
    batch_state,
    clip,
    phasor,
)

NORMAL, RECOVER, RAMP = 0, 1, 2


def _check(owner: str, name: str, value, lo: float = 0.0, hi: float = np.inf, lo_open: bool = True) -> None:
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool) \
            or not np.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")
    if (value <= lo if lo_open else value < lo) or value > hi:
        raise ValueError(f"{owner}.{name} must be in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")


class _Params:
    """Validation and dict construction shared by the parameter groups."""

    _ranges: dict[str, tuple] = {}

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for f in fields(self):
            lo, hi, lo_open = self._ranges.get(f.name, (0.0, np.inf, True))
            _check(owner, f.name, getattr(self, f.name), lo, hi, lo_open)

    @classmethod
    def coerce(cls, value, owner: str = "SensorlessPI"):
        """An instance of this group from an instance, a dict of its fields (unknown keys raise) or None."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            names = {f.name for f in fields(cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise ValueError(f"{owner}: unknown {cls.__name__} field(s) {unknown}; allowed: {sorted(names)}")
            return cls(**value)
        raise TypeError(f"{owner}: expected a {cls.__name__} or a dict of its fields, got {type(value).__name__}")


@dataclass(frozen=True, kw_only=True)
class DitherParams(_Params):
    """Slope estimation by a torque dither."""

    hz: float = 2.0  # dither frequency (rounded to a whole number of control steps per period) [Hz]
    w_target: float = 0.5  # speed response the amplitude adapts to [rad/s]
    d_min_nm: float = 5.0  # amplitude limits [N m]
    d_max_nm: float = 180.0
    d_start_nm: float = 72.0  # initial amplitude [N m]
    adapt_s: float = 0.2  # time constant of the amplitude adaptation [s]
    rel_max: float = 0.5  # amplitude at most rel_max x the torque (+ d_min_nm)
    ekf_lag_s: float = 0.057  # first-order lag of the EKF's force estimate behind the truth [s]
    w_noise: float = 0.03  # speed-noise floor of the stiff-contact lower bound [rad/s]
    stiff_factor: float = 3.0  # the lower bound is used above stiff_factor x the target slope

    _ranges = {"w_noise": (0.0, np.inf, False), "ekf_lag_s": (0.0, np.inf, False)}


@dataclass(frozen=True, kw_only=True)
class SlopeLoopParams(_Params):
    """Integral action on the relative slope error ``e = (s - s*) / s*`` (log domain)."""

    target: float = 0.6  # slope set-point s* = d mu / d xi
    ki: float = 0.1  # d ln u / dt = ki e for -1 <= e <= e_knee [1/s]
    e_knee: float = 5.0
    ki_far: float = 0.03  # extra gain per unit of e beyond e_knee [1/s]
    k_neg: float = 2.0  # past the peak (e < -1): rate -ki + k_neg (e + 1) [1/s]
    err_lo: float = -10.0  # the error is clipped to [err_lo, err_hi]
    err_hi: float = 30.0
    blind_rate: float = 0.05  # growth while the dither window is not yet clean [1/s]

    _ranges = {"err_lo": (-np.inf, -1.0, False), "blind_rate": (-np.inf, np.inf, False),
               "ki_far": (0.0, np.inf, False)}


@dataclass(frozen=True, kw_only=True)
class RampParams(_Params):
    """The fast exponential ramp at the start (and whenever far left of the peak)."""

    u_start: float = 0.025  # initial command (fraction of T_max)
    rate: float = 5.0  # d ln u / dt [1/s]
    stop: float = 0.08  # stop when the excess torque J dw/dt exceeds max(stop x |T|, stop_nm) twice
    stop_nm: float = 20.0
    back: float = 0.97  # then back off to back x the load torque ...
    back_min: float = 0.7  # ... by at most 1 - back_min
    enter: float = 15.0  # re-enter when the slope exceeds enter x the nominal target for a whole window

    _ranges = {"back": (0.0, 1.0, True), "back_min": (0.0, 1.0, True), "stop": (0.0, np.inf, False)}


@dataclass(frozen=True, kw_only=True)
class RecoveryParams(_Params):
    """Slip detection and the braking recovery back over the peak."""

    slip_rel: float = 0.1  # SlipDetector thresholds: fraction of the applied torque ...
    slip_abs1_nm: float = 60.0  # ... and the one-step / two-step floors [N m]
    slip_abs2_nm: float = 30.0
    allow_tau_s: float = 0.03  # decay of the allowance for the controller's own torque steps [s]
    allow_dither: float = 1.5  # allowance for the dither, in dither amplitudes
    drift_rel: float = 0.1  # slow runaway: mean excess torque over a dither period above
    drift_nm: float = 15.0  # max(drift_rel x |T|, drift_nm)
    cut: float = -0.3  # torque while recovering, x the load torque at the slip (negative: braking)
    restore: float = 0.88  # torque after the peak is crossed, x the largest load torque seen
    rise_n: float = 100.0  # force rise from its trough that arms the force test [N]
    drop: float = 0.015  # crossed: force fell by max(drop x best, drop_n) ...
    drop_n: float = 100.0
    drop_t: float = 0.08  # ... or the load torque by max(drop_t x best, drop_nm), twice, while decelerating
    drop_nm: float = 30.0
    max_s: float = 1.0  # recovery timeout [s]
    restore_timeout: float = 0.6  # torque after a timeout, x the largest load torque seen

    _ranges = {"cut": (-1.0, 1.0, False), "restore": (0.0, 1.5, True), "restore_timeout": (0.0, 1.5, True),
               "allow_dither": (0.0, np.inf, False)}


@dataclass(frozen=True, kw_only=True)
class AntiWindupParams(_Params):
    """Clamp of the integrator to what the drive delivers."""

    sat_margin: float = 0.05  # clamp to (1 + sat_margin) x the delivered torque ...
    sat_steps: int = 10  # ... once the command has run above it this many steps
    u_min: float = 0.005  # smallest command in the slope loop (fraction of T_max)

    _ranges = {"sat_margin": (0.0, 1.0, False)}

    def __post_init__(self) -> None:
        super().__post_init__()
        if int(self.sat_steps) != self.sat_steps:
            raise ValueError(f"AntiWindupParams.sat_steps must be a whole number >= 1, got {self.sat_steps!r}")


class _Step(NamedTuple):
    """This step's measurements and derived signals (arrays of shape (n,)), shared by the stages."""

    w: np.ndarray  # motor speed estimate [rad/s]
    a: np.ndarray  # motor acceleration estimate [rad/s^2]
    f: np.ndarray  # adhesion force estimate [N]
    t_l: np.ndarray  # load torque estimate [N m]
    cap: np.ndarray  # demand x the drive's torque limit (fraction of T_max)
    applied: np.ndarray  # torque applied over the last step [N m]
    t_load: np.ndarray  # load torque from the shaft balance over the last step [N m]
    t_avg: np.ndarray  # its two-step mean [N m]
    slipping: np.ndarray  # the slip detector's flag
    slope: np.ndarray  # d mu / d xi estimate
    full: np.ndarray  # a clean dither period is in the window
    dither: np.ndarray  # dither amplitude [N m]


class SensorlessPI:
    """Adhesion-slope seeking re-adhesion controller on the EKF outputs only (see the module docstring).

    :param scales: the env's nameplate data and observation scales (:meth:`from_env` reads them).
    :param dither: :class:`DitherParams` (or a dict of its fields).
    :param slope: :class:`SlopeLoopParams` (or a dict).
    :param ramp: :class:`RampParams` (or a dict).
    :param recovery: :class:`RecoveryParams` (or a dict).
    :param windup: :class:`AntiWindupParams` (or a dict).

    It follows the predictor protocol: ``predict(obs, state, episode_start, deterministic) -> (action,
    state)`` over a batch of envs, ``state`` a dict of per-env arrays.
    """

    name = "sensorless_pi"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit

    def __init__(self, scales: Scales, *, dither: DitherParams | dict | None = None,
                 slope: SlopeLoopParams | dict | None = None, ramp: RampParams | dict | None = None,
                 recovery: RecoveryParams | dict | None = None, windup: AntiWindupParams | dict | None = None):
        self.s = scales
        self.dither = DitherParams.coerce(dither)
        self.slope = SlopeLoopParams.coerce(slope)
        self.ramp = RampParams.coerce(ramp)
        self.recovery = RecoveryParams.coerce(recovery)
        self.windup = AntiWindupParams.coerce(windup)
        dt = scales.dt
        self.n_win = max(2, int(round(1.0 / (self.dither.hz * dt))))
        self.omega_d = 2.0 * np.pi / (self.n_win * dt)  # a whole number of samples per dither period
        self.phase = np.exp(-1j * self.omega_d * dt * np.arange(self.n_win))
        self.sine = np.sin(self.omega_d * dt * np.arange(self.n_win))
        self.to_amp = 2.0 / self.n_win / (self.omega_d * dt)  # DFT of differences -> amplitude of the signal
        self.lag_comp = 1.0 + 1j * self.omega_d * self.dither.ekf_lag_s  # undoes the EKF's lag on F_a
        self.d_adapt = dt / self.dither.adapt_s
        rc = self.recovery
        self.detector = SlipDetector(scales, rc.slip_rel, rc.slip_abs1_nm, rc.slip_abs2_nm, rc.allow_tau_s)
        self.rec_max = max(3, int(round(rc.max_s / dt)))
        self._keys = tuple(self._init(1))  # the state's names (batch_state: no fresh state on most steps)

    @classmethod
    def from_env(cls, env, **kw) -> SensorlessPI:
        """The controller for ``env`` (its nameplate data read once); ``kw`` are the parameter groups."""
        return cls(Scales.from_env(env), **kw)

    @property
    def slope_target(self) -> float:
        """The nominal slope set-point ``s*`` (each env's current one is ``state["target"]``)."""
        return self.slope.target

    def _init(self, n: int) -> dict[str, np.ndarray]:
        z = np.zeros(n)
        zi = np.zeros(n, dtype=np.int64)
        return {"k": zi.copy(), "mode": np.full(n, RAMP, dtype=np.int64), "u_i": np.full(n, self.ramp.u_start),
                "u_prev": z.copy(), "w_prev": z.copy(), "f_prev": z.copy(), "a_prev": z.copy(),
                "t_load_prev": z.copy(), "n_below": zi.copy(), "nf_below": zi.copy(),
                "buf_w": np.zeros((n, self.n_win)), "buf_f": np.zeros((n, self.n_win)),
                "clean": zi.copy(), "dither": np.full(n, self.dither.d_start_nm), "slope": z.copy(),
                "allow": z.copy(), "rec": zi.copy(), "t_slip": z.copy(), "t_best": z.copy(), "f_min": z.copy(),
                "f_best": z.copy(), "sat": zi.copy(), "noise": np.full(n, self.detector.noise_init),
                "ramp_k": zi.copy(), "n_soft": zi.copy(), "target": np.full(n, self.slope.target)}

    def features(self, state) -> np.ndarray:
        """Internal signals for a supervising policy, ``(n, 5)``: the slope estimate and the set-point over the
        nominal target (slope clipped to [-5, 20]), and the mode (normal, recovering, ramping) one-hot."""
        s0 = self.slope.target
        mode = state["mode"]
        return np.stack([clip(state["slope"] / s0, -5.0, 20.0), state["target"] / s0, mode == NORMAL,
                         mode == RECOVER, mode == RAMP], axis=1).astype(np.float32)

    def clear_of_peak(self, state, guard: float) -> np.ndarray:
        """Per env: the slope loop runs (mode NORMAL) and the slope estimate exceeds ``guard`` x the nominal
        set-point ``s*_0``, i.e. the operating point is clearly left of the adhesion peak (a supervising
        policy's climb is shielded elsewhere, :mod:`agents.residual`'s ``climb_guard``)."""
        return (state["mode"] == NORMAL) & (state["slope"] > float(guard) * self.slope.target)

    def scale_integrator(self, state, factor) -> None:
        """Multiply the integrated torque ``state["u_i"]`` by ``factor`` (per env) where the slope loop runs
        (mode NORMAL), in place: a supervising policy's integrator action (:mod:`agents.residual`). The
        loop's own limits (demand, drive, delivered torque) still apply at its next step."""
        normal = state["mode"] == NORMAL
        state["u_i"] = np.where(normal, state["u_i"] * np.asarray(factor, dtype=np.float64), state["u_i"])

    # --- stages ------------------------------------------------------------------------------------------

    def _slope(self, st, w, f, k):
        """Adhesion slope d mu / d xi from the last dither period of speed and force differences, and the
        speed response's amplitude [rad/s]."""
        p = self.dither
        rows = np.arange(w.size)
        slot = k % self.n_win
        st["buf_w"][rows, slot] = w - st["w_prev"]
        st["buf_f"][rows, slot] = f - st["f_prev"]
        sw = phasor(st["buf_w"], self.phase) * self.to_amp  # speed phasor at the dither frequency [rad/s]
        sf = phasor(st["buf_f"], self.phase) * self.to_amp * self.lag_comp  # force phasor, EKF lag undone [N]
        w_amp, f_amp = np.abs(sw), np.abs(sf)
        k_re = np.real(sf * np.conj(sw)) / np.maximum(w_amp**2, 1e-12)  # in-phase dF_a/d omega_m [N s/rad]
        k_low = f_amp / (w_amp + p.w_noise)  # a lower bound on |dF/dw| that speed noise cannot inflate
        to_slope = np.abs(w) / self.s.f_n  # dF/d omega_m -> d mu / d xi, with omega_m ~ V n_i / r
        stiff = k_low * to_slope > p.stiff_factor * self.slope.target
        return np.where(stiff, k_low, k_re) * to_slope, w_amp

    def _drift_nm(self, st) -> np.ndarray:
        """The excess torque ``J_eqv dw/dt`` averaged over the last dither period [N m]: a slow runaway past
        the peak shows as a persistent excess (the dither cancels over a whole period; noise ~3 N m)."""
        return self.s.j_eqv * st["buf_w"].sum(axis=1) / (self.n_win * self.s.dt)

    def _measure(self, o, st, reset, mode) -> tuple[_Step, np.ndarray]:
        """Scale the observation, estimate the slope, adapt the dither, run the slip detector. Returns the
        step's signals and the clean-window counter."""
        s = self.s
        w = o[:, OMEGA] * s.w_scale
        a = o[:, ACCEL] * s.a_scale
        f = o[:, ADHESION] * s.f_n
        t_l = o[:, LOAD_TORQUE] * s.t_max
        cap = clip(o[:, DEMAND], 0.0, 1.0) * s.available_fraction(w)
        if reset.any():
            for key, val in (("w_prev", w), ("f_prev", f), ("a_prev", a)):
                st[key][reset] = val[reset]
        slope, w_amp = self._slope(st, w, f, st["k"])
        clean = np.minimum(st["clean"] + 1, self.n_win)
        full = clean >= self.n_win
        ratio = clip(self.dither.w_target / np.maximum(w_amp, 1e-6), 0.5, 2.0)
        dither = np.where(full & (mode == NORMAL), st["dither"] * ratio**self.d_adapt, st["dither"])
        dither = clip(dither, self.dither.d_min_nm, self.dither.d_max_nm)
        applied = o[:, PREV_ACTION] * s.t_max  # what the env applied (a residual policy may scale our output)
        t_load = applied - s.j_eqv * a  # load torque from the shaft balance over the last step [N m]
        t_avg = 0.5 * (t_load + st["t_load_prev"])
        slipping = self.detector.slipping(a, st["a_prev"], applied, st["allow"], st["noise"]) & ~reset
        return _Step(w, a, f, t_l, cap, applied, t_load, t_avg, slipping, slope, full, dither), clean

    def _ramp_stage(self, x: _Step, st, new, u_i, mode, clean):
        """RAMP: fast exponential ramp until the creep acceleration shows the contact softening, then back
        off below the load torque and hand over to the slope loop. Returns (u_i, mode, clean, stop)."""
        p, s = self.ramp, self.s
        ramping = mode == RAMP
        if not ramping.any():  # no env ramps: the counters restart, nothing else moves
            zero = np.zeros(mode.shape, dtype=np.int64)
            new.update(ramp_k=zero, n_soft=zero.copy())
            return u_i, mode, clean, ramping
        ramp_k = np.where(ramping, st["ramp_k"] + 1, 0)
        _, ex2 = self.detector.excess(x.a, st["a_prev"], st["allow"])
        softening = ramping & (ex2 > np.maximum(p.stop * np.abs(x.applied), p.stop_nm))
        n_soft = np.where(softening & (ramp_k > 3), st["n_soft"] + 1, 0)
        soft = n_soft >= 2
        stop = ramping & (soft | (u_i >= x.cap))
        u_i = np.where(ramping & ~stop, u_i * np.exp(p.rate * s.dt), u_i)
        back = clip(p.back * x.t_avg / s.t_max, p.back_min * u_i, u_i)
        u_i = np.where(stop & soft, back, u_i)
        mode = np.where(stop, NORMAL, mode)
        clean = np.where(ramping, 0, clean)
        new.update(ramp_k=ramp_k, n_soft=n_soft)
        return u_i, mode, clean, stop

    def _slope_loop(self, x: _Step, st, u_i, mode, stop):
        """NORMAL: integral action on the relative slope error (log domain); back to RAMP far left of the
        peak. Returns (u_i, mode, enter) with ``enter`` the envs that start a recovery (sudden slip or a
        slow drift past the peak)."""
        p, s, rc = self.slope, self.s, self.recovery
        normal = (mode == NORMAL) & ~stop
        target = st["target"]  # the set-point s* (a supervisor may set it per env; agents/residual.py)
        err = clip((x.slope - target) / target, p.err_lo, p.err_hi)
        left = p.ki * np.minimum(err, p.e_knee) + p.ki_far * np.maximum(err - p.e_knee, 0.0)
        rate = np.where(err >= -1.0, left, -p.ki + p.k_neg * (err + 1.0))
        u_i = np.where(normal, u_i * np.exp(np.where(x.full, rate, p.blind_rate) * s.dt), u_i)
        far = normal & x.full & (x.slope > self.ramp.enter * p.target) & (u_i < x.cap - x.dither / s.t_max)
        mode = np.where(far, RAMP, mode)
        drift_nm = self._drift_nm(st)
        drifting = x.full & (drift_nm > np.maximum(rc.drift_rel * np.abs(x.applied), rc.drift_nm))
        return u_i, mode, normal & (x.slipping | drifting)

    def _recovery(self, x: _Step, st, new, u_i, mode, clean, enter):
        """RECOVER: brake while the wheel decelerates back over the peak, restore when it is crossed (or
        on a timeout). Returns (u_i, mode, clean)."""
        p, s = self.recovery, self.s
        f, a, t_avg = x.f, x.a, x.t_avg
        if not (enter.any() or (mode == RECOVER).any()):  # no env recovers: only the counters move
            zero = np.zeros(mode.shape, dtype=np.int64)
            new.update(rec=st["rec"] + 1, t_slip=st["t_slip"], t_best=st["t_best"], n_below=zero,
                       nf_below=zero.copy(), f_min=st["f_min"], f_best=st["f_best"])
            return u_i, mode, clean
        rec = np.where(enter, 0, st["rec"] + 1)
        t_slip = np.where(enter, np.maximum(x.t_load, 0.0), st["t_slip"])
        t_best = np.where(enter, 0.0, st["t_best"])
        f_min = np.where(enter, f, st["f_min"])
        f_best = np.where(enter, 0.0, st["f_best"])
        mode = np.where(enter, RECOVER, mode)
        inrec = (mode == RECOVER) & ~enter
        t_slip = np.where(inrec & x.slipping, np.minimum(t_slip, np.maximum(x.t_load, 0.0)), t_slip)
        t_best = np.where(inrec & (rec >= 2), np.maximum(t_best, t_avg), t_best)
        f_min = np.where(inrec, np.minimum(f_min, f), f_min)
        f_best = np.where(inrec & ((f_best > 0) | (f > f_min + p.rise_n)), np.maximum(f_best, f), f_best)
        f_below = (f_best > 0) & (f < f_best - np.maximum(p.drop * f_best, p.drop_n))
        nf_below = np.where(inrec & f_below, st["nf_below"] + 1, 0)
        fell_f = nf_below >= 2
        below = (t_best > 0) & (t_avg < t_best - np.maximum(p.drop_t * t_best, p.drop_nm))
        n_below = np.where(inrec & below, st["n_below"] + 1, 0)
        fell_t = n_below >= 2
        crossed = (fell_f | fell_t) & (a < 0.0)
        timeout = rec >= self.rec_max
        leave = inrec & (rec >= 3) & (crossed | timeout)
        peak_nm = np.where(f_best > 0, f_best / s.force_per_torque, np.where(t_best > 0, t_best, t_slip))
        level = np.where(crossed, p.restore, p.restore_timeout) * peak_nm
        u_i = np.where(mode == RECOVER, p.cut * t_slip / s.t_max, u_i)
        u_i = np.where(leave, np.maximum(level, p.cut * t_slip) / s.t_max, u_i)
        mode = np.where(leave, NORMAL, mode)
        clean = np.where((mode == RECOVER) | leave, 0, clean)
        new.update(rec=rec, t_slip=t_slip, t_best=t_best, n_below=n_below, nf_below=nf_below, f_min=f_min,
                   f_best=f_best)
        return u_i, mode, clean

    def _anti_windup(self, x: _Step, st, new, u_i, mode):
        """Clamp the integrator to what the drive delivers, ``T_e = T_L^ + J_eqv dw/dt``, once the command has
        run above it for ``sat_steps`` steps. Returns u_i."""
        p, s = self.windup, self.s
        t_e = x.t_l + s.j_eqv * 0.5 * (x.a + st["a_prev"])
        over = (mode == NORMAL) & (u_i * s.t_max > (1.0 + p.sat_margin) * t_e + 2.0 * x.dither)
        sat = np.where(over, st["sat"] + 1, 0)
        new.update(sat=sat)
        return np.where(sat >= int(p.sat_steps), np.minimum(u_i, ((1.0 + p.sat_margin) * t_e + x.dither) / s.t_max),
                        u_i)

    def _output(self, x: _Step, st, u_i, mode, clean, k):
        """Integrator + dither, below the demand and the drive's limit. Returns (u, u_i, clean, d) with ``d``
        the dither amplitude applied (fraction of T_max; 0 outside the slope loop)."""
        s = self.s
        normal = mode == NORMAL
        d = np.minimum(x.dither / s.t_max, self.dither.rel_max * u_i + self.dither.d_min_nm / s.t_max)
        u_min = self.windup.u_min
        u_i = np.where(normal, clip(u_i, u_min, np.maximum(x.cap - d, u_min)), u_i)
        u_raw = u_i + np.where(normal, d * self.sine[k % self.n_win], 0.0)
        u = clip(np.minimum(x.cap, u_raw), -1.0, 1.0)
        clean = np.where(u_raw > x.cap, 0, clean)
        return u, u_i, clean, np.where(normal, d, 0.0)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        """Actions ``(n, 1)`` (float32) for a batch of observations, and the new state."""
        s = self.s
        o = as_batch(obs, s.obs_dim)
        st, reset = batch_state(state, o.shape[0], episode_start, self._init, self._keys)
        k = st["k"]
        mode, u_i = st["mode"].copy(), st["u_i"].copy()
        new: dict[str, np.ndarray] = {}

        x, clean = self._measure(o, st, reset, mode)
        u_i, mode, clean, stop = self._ramp_stage(x, st, new, u_i, mode, clean)
        u_i, mode, enter = self._slope_loop(x, st, u_i, mode, stop)
        u_i, mode, clean = self._recovery(x, st, new, u_i, mode, clean, enter)
        u_i = self._anti_windup(x, st, new, u_i, mode)
        u, u_i, clean, d = self._output(x, st, u_i, mode, clean, k)

        steady = (st["mode"] == NORMAL) & (mode == NORMAL) & ~x.slipping & ~reset
        noise = self.detector.next_noise(st["noise"], x.a, st["a_prev"], steady)
        allow = self.detector.next_allow(st["allow"], u, st["u_prev"], self.recovery.allow_dither * d * s.t_max)
        st.update(new)
        st.update(k=k + 1, mode=mode, u_i=u_i, u_prev=u, w_prev=x.w, f_prev=x.f, a_prev=x.a, t_load_prev=x.t_load,
                  clean=clean, dither=x.dither, slope=x.slope, allow=allow, noise=noise)
        return u.astype(np.float32)[:, None], st
