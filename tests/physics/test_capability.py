"""The drive's steady-state torque capability (railgym.physics.capability) against an independent brute-force
search, its bounds, and the closed-loop drive: held at speed under an excessive command, the RFOC drive
settles on the capability (the flux-seeking field weakening finds the flux that allows the most torque)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from railgym.physics.capability import capability_table, torque_capability
from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.physics.vehicle import VehicleParams
from railgym.presets import paper, traction

PRESETS = {"traction": traction, "paper": paper}


def _brute_force(d, omega, modulation):
    """Dense (flux, i_q) grid straight from the steady-state equations (no bisection, no refinement)."""
    m = d.motor
    psi_cap = d.flux_ref * min(1.0, d.base_speed / omega)
    psi = np.linspace(psi_cap / 1500, psi_cap, 1500)[:, None]
    i_d = psi / m.l_m
    i_q = np.linspace(0.0, d.current_limit, 3000)[None, :]
    w_e = m.n_p * omega + m.r_r * i_q / (m.l_r * i_d)
    u = np.hypot(m.r_s * i_d - w_e * m.sigma * m.l_s * i_q, m.r_s * i_q + w_e * m.l_s * i_d)
    ok = (u <= modulation * d.max_voltage) & (i_d**2 + i_q**2 <= d.current_limit**2)
    t = np.where(ok, 1.5 * m.n_p * m.l_m / m.l_r * psi * i_q, 0.0)
    return min(t.max(), float(d.torque_available(omega)))


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("ratio", [0.5, 1.0, 1.3, 1.8, 2.6, 4.0])
def test_capability_matches_a_brute_force_search(name, ratio):
    d = PRESETS[name]().drive
    omega = ratio * d.base_speed
    for modulation in (0.95, 1.0):
        ref = _brute_force(d, omega, modulation)
        got = float(torque_capability(d, omega, modulation))
        assert got == pytest.approx(ref, rel=3e-3)
        assert got >= ref * (1 - 1e-3)  # the refined optimum is not below the grid's


@pytest.mark.parametrize("name", list(PRESETS))
def test_capability_is_bounded_by_the_nameplate_and_falls_with_speed(name):
    d = PRESETS[name]().drive
    w = np.linspace(0.0, 4.0 * d.base_speed, 81)
    cap = torque_capability(d, w)
    assert np.all(cap <= d.torque_available(w) * (1 + 1e-12))
    assert np.all(np.diff(cap) <= 1e-9)
    np.testing.assert_allclose(torque_capability(d, -w), cap)  # |omega|
    assert np.all(torque_capability(d, w, 1.0) >= cap - 1e-9)
    # far above base speed the voltage binds: well below P_max / omega
    assert cap[-1] < 0.7 * float(d.torque_available(w[-1]))
    ww, tab = capability_table(d, w[-1], n=81)
    np.testing.assert_allclose(ww, w)
    np.testing.assert_allclose(tab, cap)


def test_traction_capability_equals_the_nameplate_up_to_1_2_x_base_speed():
    d = traction().drive
    w = np.linspace(0.0, 1.2 * d.base_speed, 25)
    np.testing.assert_allclose(torque_capability(d, w), d.torque_available(w), rtol=1e-9)


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("ratio", [1.0, 1.5, 2.2])
def test_closed_loop_drive_settles_on_the_capability(name, ratio):
    """The wheelset is made so heavy that the motor holds its speed (the rail cannot stop a 20x command
    otherwise); after 8 rotor time constants the delivered torque is within 1.5 % of the capability and
    never above the inverter's hard ceiling (modulation 1)."""
    pre = PRESETS[name]()
    d, dt = pre.drive, pre.plant.drivetrain
    omega = ratio * d.base_speed
    plant = dataclasses.replace(pre.plant, drivetrain=dataclasses.replace(dt, j_w_r=1e7, j_w_l=1e7),
                                vehicle=VehicleParams(mode="constant", speed=omega * dt.r / dt.n_i))
    sim = Simulator(plant, RailSchedule.constant("dry"), drive=d)
    sim.reset(x0=plant.initial_state(flux=d.flux_ref * min(1.0, 1.0 / ratio)))
    n = int(round(8 * pre.plant.motor.rotor_time_constant / d.sample_period))
    tr = sim.run_torque(np.full(n, 20.0 * d.torque_limit))
    settled = tr["t_e"][-n // 10:].mean()
    w_end = abs(tr["omega_m"][-1])
    assert settled == pytest.approx(float(torque_capability(d, w_end)), rel=0.015)
    assert tr["t_e"][n // 2:].max() <= 1.01 * float(torque_capability(d, w_end, 1.0))


def test_bad_input_names_the_parameter():
    d = traction().drive
    with pytest.raises(ValueError, match="modulation"):
        torque_capability(d, 100.0, 1.5)
    with pytest.raises(ValueError, match="omega_m"):
        torque_capability(d, np.nan)
    with pytest.raises(ValueError, match="drive"):
        torque_capability(object(), 100.0)
    with pytest.raises(ValueError, match="omega_top"):
        capability_table(d, -1.0)
