"""Stator-current sensors: the measurement ``z = [i_sa, i_sb] + v`` of eq. (14), with ``v ~ N(0, R)``.

    z = Q_q(i + n + offset),   n = L e,  L L^T = R,  e ~ N(0, I)

with ``Q_q`` a mid-tread quantiser of step ``q`` (``q * floor(x / q + 1/2)``; ``q = 0``: none) and a
constant ``offset`` [A] (a sensor bias, 0 by default). The applied voltages are known to the estimator
exactly (they are the inverter's command, held over the sample).

Randomness stays in seeded numpy Generators on the Python side: ``draw_current_noise`` turns a Generator
into noise arrays, and the compiled ``current_sensor_kernel`` only adds and quantises the numbers it is
given, so that a compiled loop (the env, the experiments) is reproducible from the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from railgym._validation import check_finite, check_nonnegative


@nb.njit(cache=True, inline="always")
def _quantise(v, quant):
    if quant > 0.0:
        return quant * math.floor(v / quant + 0.5)
    return v


@nb.njit(cache=True)
def current_sensor_kernel(i_a, i_b, n_a, n_b, offset_a, offset_b, quant):
    """Measured currents ``(z_a, z_b)`` [A] from the true ones, pre-drawn noise ``n_a, n_b`` [A] (already
    scaled to the covariance R), an offset [A] and a quantisation step [A] (0: none)."""
    return _quantise(i_a + n_a + offset_a, quant), _quantise(i_b + n_b + offset_b, quant)


@nb.njit(cache=True)
def current_sensor_seq_kernel(i_seq, noise, offset_a, offset_b, quant, z_out):
    """``current_sensor_kernel`` over a sequence: ``i_seq``, ``noise``, ``z_out`` (n, 2)."""
    for k in range(i_seq.shape[0]):
        za, zb = current_sensor_kernel(i_seq[k, 0], i_seq[k, 1], noise[k, 0], noise[k, 1], offset_a, offset_b,
                                       quant)
        z_out[k, 0] = za
        z_out[k, 1] = zb


def _check_r(R, owner: str) -> np.ndarray:
    r = np.array(R, dtype=np.float64)
    if r.shape != (2, 2) or not np.all(np.isfinite(r)):
        raise ValueError(f"{owner}.R must be a finite (2, 2) matrix, got shape {r.shape}")
    if np.max(np.abs(r - r.T)) > 1e-12 * max(float(np.max(np.abs(r))), 1e-300):
        raise ValueError(f"{owner}.R must be symmetric")
    try:
        np.linalg.cholesky(r)
    except np.linalg.LinAlgError:
        raise ValueError(f"{owner}.R must be positive definite, eigenvalues {np.linalg.eigvalsh(r)}") from None
    return 0.5 * (r + r.T)


def draw_current_noise(rng: np.random.Generator, n: int, R) -> np.ndarray:
    """``n`` noise samples (n, 2) [A] with covariance ``R`` from the Generator ``rng``."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"draw_current_noise: rng must be a numpy Generator, got {type(rng).__name__}")
    r = _check_r(R, "draw_current_noise")
    if int(n) != n or n < 0:
        raise ValueError(f"draw_current_noise: n must be an integer >= 0, got {n!r}")
    lo = np.linalg.cholesky(r)
    return rng.standard_normal((int(n), 2)) @ lo.T


@dataclass(frozen=True, kw_only=True, eq=False)
class CurrentSensor:
    """Two stator-current sensors (alpha, beta), SI units.

    | field | unit | meaning |
    |---|---|---|
    | R | A^2 | noise covariance (2, 2); default the paper's R = diag(3.39e-4, 3.39e-4) x 2 |
    | offset | A | constant bias [offset_a, offset_b] |
    | quantisation | A | quantisation step (0: none) |

    >>> import numpy as np
    >>> s = CurrentSensor()
    >>> z = s.measure(np.array([[1.0, 2.0]]), np.random.default_rng(0))
    >>> z.shape
    (1, 2)
    """

    R: np.ndarray = field(default_factory=lambda: np.diag([3.39e-4, 3.39e-4]) * 2.0)
    offset: tuple[float, float] = (0.0, 0.0)
    quantisation: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "R", _check_r(self.R, "CurrentSensor"))
        off = tuple(float(v) for v in np.asarray(self.offset, dtype=float).ravel())
        if len(off) != 2:
            raise ValueError(f"CurrentSensor.offset must have two entries, got {self.offset!r}")
        check_finite("CurrentSensor", "offset[0]", off[0])
        check_finite("CurrentSensor", "offset[1]", off[1])
        object.__setattr__(self, "offset", off)
        check_nonnegative("CurrentSensor", "quantisation", float(self.quantisation))
        object.__setattr__(self, "quantisation", float(self.quantisation))

    def draw_noise(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Noise (n, 2) [A] for ``n`` samples, for use with ``measure_with_noise`` or the kernels."""
        return draw_current_noise(rng, n, self.R)

    def measure_with_noise(self, i_ab, noise) -> np.ndarray:
        """Measured currents for true currents ``i_ab`` ((2,) or (n, 2)) and pre-drawn ``noise`` (same shape)."""
        i = np.asarray(i_ab, dtype=np.float64)
        e = np.asarray(noise, dtype=np.float64)
        single = i.shape == (2,)
        i2 = np.ascontiguousarray(i.reshape(1, 2) if single else i)
        e2 = np.ascontiguousarray(e.reshape(1, 2) if e.shape == (2,) else e)
        if i2.ndim != 2 or i2.shape[1] != 2 or e2.shape != i2.shape:
            raise ValueError(f"CurrentSensor: i_ab must have shape (2,) or (n, 2) and noise the same shape, "
                             f"got {i.shape} and {e.shape}")
        if not (np.all(np.isfinite(i2)) and np.all(np.isfinite(e2))):
            raise ValueError("CurrentSensor: i_ab and noise must be finite")
        z = np.empty_like(i2)
        current_sensor_seq_kernel(i2, e2, self.offset[0], self.offset[1], self.quantisation, z)
        return z[0] if single else z

    def measure(self, i_ab, rng: np.random.Generator) -> np.ndarray:
        """Measured currents for true currents ``i_ab`` ((2,) or (n, 2)), noise drawn from ``rng``."""
        i = np.asarray(i_ab, dtype=np.float64)
        n = 1 if i.shape == (2,) else (i.shape[0] if i.ndim == 2 else -1)
        if n < 0:
            raise ValueError(f"CurrentSensor.measure: i_ab must have shape (2,) or (n, 2), got {i.shape}")
        e = self.draw_noise(rng, n)
        return self.measure_with_noise(i, e[0] if i.shape == (2,) else e)
