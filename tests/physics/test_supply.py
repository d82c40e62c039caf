"""Sinusoidal V/f supply: closed-form voltage, the frequency ramp's phase, and the zero-order hold seen by
the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.physics.supply import SupplyParams
from railgym.presets import paper


def test_constant_frequency_is_a_rotating_vector():
    s = SupplyParams(amplitude=326.6, frequency=50.0)
    for t in np.linspace(0.0, 0.1, 37):
        np.testing.assert_allclose(s.voltage(t), 326.6 * np.array([math.cos(100 * math.pi * t),
                                                                  math.sin(100 * math.pi * t)]), atol=1e-9)


def test_frequency_ramp_and_v_over_f():
    """f(t) = f_end t / T_r during the ramp: phase pi f_end t^2 / T_r, then 2 pi f_end (t - T_r / 2); the
    amplitude is boost + (U - boost) min(1, f / f_rated)."""
    u, f_end, ramp, boost, f_rated = 400.0, 60.0, 2.0, 20.0, 50.0
    s = SupplyParams(amplitude=u, frequency=f_end, ramp_time=ramp, boost_voltage=boost, rated_frequency=f_rated)
    for t in np.linspace(0.0, 4.0, 401):
        f = f_end * min(t / ramp, 1.0)
        phase = math.pi * f_end * t * t / ramp if t < ramp else 2 * math.pi * f_end * (t - ramp / 2)
        amp = boost + (u - boost) * min(1.0, f / f_rated)
        np.testing.assert_allclose(s.voltage(t), amp * np.array([math.cos(phase), math.sin(phase)]), atol=1e-8)
    # the phase is continuous and its rate is 2 pi f (numerically, across the end of the ramp)
    h = 1e-7
    for t in (0.5, 1.5, ramp - 1e-4, ramp + 1e-4, 3.0):
        a0, a1 = (math.atan2(*s.voltage(x)[::-1]) for x in (t - h, t + h))
        rate = ((a1 - a0 + math.pi) % (2 * math.pi) - math.pi) / (2 * h)
        assert rate == pytest.approx(2 * math.pi * f_end * min(t / ramp, 1.0), rel=1e-5)


def test_plant_sees_the_supply_held_over_each_sample():
    pre = paper()
    sim = Simulator(pre.plant, RailSchedule.constant("dry"), supply=pre.supply)
    tr = sim.run_supply(0.05)
    ts = pre.supply.sample_period
    starts = tr["t"] - ts
    expected = np.array([pre.supply.voltage(t) for t in starts])
    np.testing.assert_allclose(np.column_stack([tr["u_sa"], tr["u_sb"]]), expected, atol=1e-9)
    assert np.all(tr["t_ref"] == 0.0)
