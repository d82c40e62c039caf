"""Sinusoidal voltage supply with a V/f ramp: the paper's "AC drive with a sinusoidal input voltage".

The supply frequency ramps linearly from 0 to ``frequency`` over ``ramp_time`` (0: no ramp), and the
amplitude follows the V/f law ``U(f) = boost + (amplitude - boost) min(1, f / rated_frequency)``. The
voltage is sampled at the start of each drive sample and held over it (zero-order hold, the inverter's
average model), so the plant and any estimator see the same piecewise-constant voltage.

Voltages are amplitude-invariant (alpha, beta) components: ``amplitude`` is the phase peak voltage
(``sqrt(2/3)`` times the line-to-line rms voltage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from railgym._validation import check_nonnegative, check_positive

S_AMP, S_FREQ, S_RAMP, S_BOOST, S_FRATED, S_TS = 0, 1, 2, 3, 4, 5
SUPPLY_VECTOR_SIZE = 6


@dataclass(frozen=True, kw_only=True)
class SupplyParams:
    """| field | unit | meaning |
    |---|---|---|
    | amplitude | V | phase peak voltage at and above ``rated_frequency`` |
    | frequency | Hz | final supply frequency |
    | ramp_time | s | time of the linear frequency ramp from 0 (0: start at ``frequency``) |
    | boost_voltage | V | V/f boost at zero frequency |
    | rated_frequency | Hz | frequency at which the amplitude reaches ``amplitude`` (0: = frequency) |
    | sample_period | s | voltage hold period |
    """

    amplitude: float
    frequency: float
    ramp_time: float = 0.0
    boost_voltage: float = 0.0
    rated_frequency: float = 0.0
    sample_period: float = 1e-3

    def __post_init__(self) -> None:
        owner = "SupplyParams"
        check_positive(owner, "amplitude", self.amplitude)
        check_positive(owner, "frequency", self.frequency)
        check_nonnegative(owner, "ramp_time", self.ramp_time)
        check_nonnegative(owner, "boost_voltage", self.boost_voltage)
        check_nonnegative(owner, "rated_frequency", self.rated_frequency)
        check_positive(owner, "sample_period", self.sample_period)
        if self.boost_voltage > self.amplitude:
            raise ValueError(f"{owner}.boost_voltage must be <= amplitude ({self.amplitude}), "
                             f"got {self.boost_voltage}")

    def pack(self) -> np.ndarray:
        s = np.zeros(SUPPLY_VECTOR_SIZE)
        s[S_AMP], s[S_FREQ], s[S_RAMP], s[S_BOOST] = self.amplitude, self.frequency, self.ramp_time, \
            self.boost_voltage
        s[S_FRATED] = self.rated_frequency if self.rated_frequency > 0 else self.frequency
        s[S_TS] = self.sample_period
        return s

    def voltage(self, t: float) -> np.ndarray:
        out = np.empty(2)
        supply_voltage_kernel(float(t), self.pack(), out)
        return out


@nb.njit(cache=True)
def supply_voltage_kernel(t, s, out):
    """The (alpha, beta) supply voltage at time ``t`` into ``out`` (2,)."""
    f_end, ramp = s[S_FREQ], s[S_RAMP]
    if ramp > 0.0 and t < ramp:
        f = f_end * t / ramp
        phase = math.pi * f_end * t * t / ramp
    elif ramp > 0.0:
        f = f_end
        phase = math.pi * f_end * ramp + 2.0 * math.pi * f_end * (t - ramp)
    else:
        f = f_end
        phase = 2.0 * math.pi * f_end * t
    amp = s[S_BOOST] + (s[S_AMP] - s[S_BOOST]) * min(1.0, f / s[S_FRATED])
    out[0] = amp * math.cos(phase)
    out[1] = amp * math.sin(phase)
