"""RFOC torque drive on the real plant: step tracking at the designed bandwidth, the current, voltage and
torque/power limits, field weakening, and the voltage-limit behaviour near base speed."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from railgym.physics.capability import torque_capability
from railgym.physics.drive import DS_FW, DS_UMOD, FW_MAX_REDUCTION, FW_MODULATION, drive_kernel, new_drive_state
from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.physics.vehicle import VehicleParams
from railgym.presets import paper, traction

PRESETS = {"traction": traction, "paper": paper}


def _run(pre, speed_ratio, t_cmd, flux=None):
    """The preset's plant at a held vehicle speed where the motor runs at ``speed_ratio`` x base speed (zero
    creepage), pre-magnetised to ``flux`` (default: the drive's flux reference at that speed), dry rail."""
    dt, d = pre.plant.drivetrain, pre.drive
    omega = speed_ratio * d.base_speed
    plant = dataclasses.replace(pre.plant, vehicle=VehicleParams(mode="constant", speed=omega * dt.r / dt.n_i))
    sim = Simulator(plant, RailSchedule.constant("dry"), drive=d)
    psi0 = d.flux_ref * min(1.0, 1.0 / speed_ratio) if flux is None else flux
    sim.reset(x0=plant.initial_state(flux=psi0))
    omega0 = sim.x[4]
    return sim, sim.run_torque(np.asarray(t_cmd, dtype=float)), omega0


def _samples(pre, seconds):
    return int(round(seconds / pre.drive.sample_period))


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("speed_ratio", [0.3, 0.9])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_torque_step_tracked_at_the_loop_bandwidth(name, speed_ratio, sign):
    """Each current loop is designed to close as omega_c / (s + omega_c): a torque step reaches 90 % at
    ln(10)/omega_c (within the sampling), without overshoot, with no steady-state error."""
    pre = PRESETS[name]()
    d = pre.drive
    wc, ts = d.current_bandwidth, d.sample_period
    target = sign * 0.5 * float(d.torque_available(speed_ratio * d.base_speed))
    n0, n1 = _samples(pre, 0.01), _samples(pre, 0.1)
    _, tr, _ = _run(pre, speed_ratio, np.r_[np.zeros(n0), np.full(n1, target)])
    te = sign * tr["t_e"][n0:]
    t90 = (int(np.argmax(te >= 0.9 * abs(target))) + 1) * ts
    assert t90 <= 3.0 / wc + 3 * ts
    assert abs(t90 - math.log(10.0) / wc) <= 2 * ts
    assert te.max() <= 1.02 * abs(target)
    settled = te[int(round(20.0 / wc / ts)):]
    np.testing.assert_allclose(settled, abs(target), rtol=5e-3)
    assert abs(tr["t_e"][:n0]).max() < 0.05 * abs(target)  # hardly any torque before the step


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize("speed_ratio", [0.3, 0.9, 1.0, 1.5])
def test_current_voltage_and_torque_limits_under_excessive_command(name, speed_ratio):
    pre = PRESETS[name]()
    d = pre.drive
    cmd = 20.0 * d.torque_limit
    sim, tr, omega0 = _run(pre, speed_ratio, np.full(_samples(pre, 0.5), cmd))
    i_mag = np.hypot(tr["i_sa"], tr["i_sb"])
    u_mag = np.hypot(tr["u_sa"], tr["u_sb"])
    assert i_mag.max() <= 1.01 * d.current_limit
    assert u_mag.max() <= d.dc_link_voltage / math.sqrt(3.0) * (1 + 1e-12)
    # the torque reference never exceeds min(T_max, P_max / |omega|) at the sample's starting speed
    omega_start = np.r_[omega0, tr["omega_m"][:-1]]
    limit = np.minimum(d.torque_limit, d.power_limit / np.abs(omega_start))
    assert np.all(tr["t_ref"] <= limit * (1 + 1e-12))
    assert np.all(tr["t_ref"] > 0.0)
    # non-vacuous: one of the limits is active
    active = (i_mag.max() > 0.9 * d.current_limit or u_mag.max() > 0.999 * d.max_voltage
              or tr["t_ref"].max() > 0.999 * limit.min()
              or tr["t_ref"][-1] > 0.95 * float(torque_capability(d, omega0)))  # the voltage-limited torque
    assert active


def test_torque_limit_reached_below_the_power_corner_and_power_limit_above():
    """traction at 0.3 x base speed: T_max (3.6 kN m) is delivered, negative commands mirror; at 0.8 x base
    speed (above its P_max / T_max corner): t_ref = P_max / omega and the torque follows it; paper at 1.2 x
    base speed: the voltage limits t_ref below P_max / omega and the torque follows it."""
    pre = traction()
    for sign in (1.0, -1.0):
        _, tr, _ = _run(pre, 0.3, np.full(_samples(pre, 0.1), sign * 1e5))
        assert tr["t_ref"][-1] == pytest.approx(sign * pre.drive.torque_limit, rel=1e-12)
        assert tr["t_e"][-1] == pytest.approx(sign * pre.drive.torque_limit, rel=5e-3)
    d = pre.drive
    _, tr, omega0 = _run(pre, 0.8, np.full(_samples(pre, 0.3), 1e5))
    omega_start = np.r_[omega0, tr["omega_m"][:-1]]
    # traction below base speed and above its P_max / T_max corner (236 rad/s): the power limit binds
    assert d.power_limit / omega0 < d.torque_limit
    np.testing.assert_allclose(tr["t_ref"][:20], d.power_limit / omega_start[:20], rtol=1e-12)
    np.testing.assert_allclose(tr["t_e"][-10:], tr["t_ref"][-10:], rtol=0.01)
    pre = paper()
    d = pre.drive
    # paper at 1.2 x base speed (its corner is at base speed): the voltage binds first; t_ref stays below
    # P_max / omega and the torque follows it
    _, tr, omega0 = _run(pre, 1.2, np.full(_samples(pre, 0.3), 1e4))
    omega_start = np.r_[omega0, tr["omega_m"][:-1]]
    assert np.all(tr["t_ref"] <= d.power_limit / omega_start * (1 + 1e-12))
    np.testing.assert_allclose(tr["t_e"][-10:], tr["t_ref"][-10:], rtol=0.01)
    np.testing.assert_allclose(d.torque_available(np.array([0.0, 50.0, 200.0])),
                               [d.torque_limit, min(d.torque_limit, d.power_limit / 50.0), d.power_limit / 200.0])


@pytest.mark.parametrize("speed_ratio", [0.9, 1.0])
def test_no_voltage_lock_up_near_base_speed(speed_ratio):
    """Regression: with the voltage limit scaling u_d and u_q alike, an excessive command near base speed
    starved the d axis, the flux rose 24 % above rated and the torque settled at a fifth of its reference.
    With d-axis priority the flux stays at or below rated and the torque follows its reference."""
    pre = traction()
    d = pre.drive
    _, tr, _ = _run(pre, speed_ratio, np.full(_samples(pre, 0.6), 20.0 * d.torque_limit))
    psi = np.hypot(tr["psi_ra"], tr["psi_rb"])
    assert psi.max() <= 1.005 * d.flux_ref
    late = tr["t"] > 0.05
    assert np.all(tr["t_e"][late] >= 0.95 * tr["t_ref"][late])
    assert np.hypot(tr["u_sa"], tr["u_sb"]).max() == pytest.approx(d.max_voltage, rel=1e-9)  # it did saturate


@pytest.mark.parametrize("name", list(PRESETS))
def test_field_weakening_reduces_the_flux_above_base_speed(name):
    """Constant speed, moderate torque (no voltage limit), 8 rotor time constants: the rotor-flux loop
    settles the flux on psi_n min(1, omega_base / omega), and the flux falls with speed above base speed.
    The voltage-feedback field weakening stays inactive (r_fw = 0) while the modulation is below 0.95."""
    pre = PRESETS[name]()
    d, m = pre.drive, pre.plant.motor
    ratios = (0.5, 0.9, 1.2, 1.5, 2.0)
    psi_end = []
    for ratio in ratios:
        omega = ratio * d.base_speed
        sim, tr, _ = _run(pre, ratio, np.full(_samples(pre, 8 * m.rotor_time_constant),
                                              0.3 * float(d.torque_available(omega))))
        psi = np.hypot(tr["psi_ra"], tr["psi_rb"])
        assert psi.max() <= d.flux_ref * (1 + 5e-3)  # the flux loop's transient overshoot stays below 0.5 %
        assert sim.dstate[DS_FW] == 0.0
        law = d.flux_ref * min(1.0, d.base_speed / abs(tr["omega_m"][-1]))
        assert psi[-1] == pytest.approx(law, rel=1e-3)
        psi_end.append(psi[-1])
        assert abs(psi[-1] - psi[-int(0.05 / d.sample_period)]) < 2e-3 * psi[-1]  # settled
    assert all(a > b for a, b in zip(psi_end, psi_end[1:], strict=False))
    assert psi_end[-1] < 0.6 * psi_end[1]  # 2 x base speed against 0.9 x base speed


def test_voltage_feedback_field_weakening_keeps_the_torque_on_its_reference():
    """paper at 1.2 x base speed under an excessive command: the 1/omega flux alone leaves no voltage for
    the torque current; the voltage loop lowers the flux until |u| / u_max = 0.95 and the delivered torque
    then equals the drive's (current-limited) reference."""
    pre = paper()
    d, m = pre.drive, pre.plant.motor
    sim, tr, _ = _run(pre, 1.2, np.full(_samples(pre, 8 * m.rotor_time_constant), 1e4))
    assert 0.0 < sim.dstate[DS_FW] < FW_MAX_REDUCTION
    assert sim.dstate[DS_UMOD] == pytest.approx(FW_MODULATION, abs=2e-3)
    assert tr["t_e"][-1] == pytest.approx(tr["t_ref"][-1], rel=5e-3)
    assert np.hypot(tr["psi_ra"][-1], tr["psi_rb"][-1]) < 0.9 * d.flux_ref * d.base_speed / abs(tr["omega_m"][-1])


def test_steady_rotor_flux_reaches_its_reference_below_base_speed():
    """With the voltage held over a sample while the frame turns by omega_e T_s, the sample-average i_d is
    below the sampled one (indirect flux control alone left traction's flux 19 % short at 0.9 x base speed,
    2 kHz); the drive's rotor-flux loop removes that deficit."""
    pre = traction()
    d, m = pre.drive, pre.plant.motor
    _, tr, _ = _run(pre, 0.9, np.full(_samples(pre, 8 * m.rotor_time_constant),
                                      0.3 * float(d.torque_available(0.9 * d.base_speed))))
    assert np.hypot(tr["psi_ra"][-1], tr["psi_rb"][-1]) == pytest.approx(d.flux_ref, rel=0.03)


def test_drive_output_rotates_with_the_flux_angle():
    """The drive works in the rotor-flux frame: rotating the measured currents and the flux source by any
    angle rotates the commanded voltage by the same angle and leaves its internal state unchanged."""
    pre = traction()
    dvec = pre.drive.pack()
    rng = np.random.default_rng(11)
    for _ in range(20):
        i = rng.normal(0, 300.0, 2)
        psi = rng.uniform(0.5, 1.3) * np.array([1.0, 0.0])
        w, t_cmd = rng.uniform(-300, 300), rng.uniform(-3000, 3000)
        s0 = new_drive_state()
        s0[:2] = rng.normal(0, 50.0, 2)
        th = rng.uniform(0, 2 * math.pi)
        r = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        u0, u1 = np.zeros(2), np.zeros(2)
        s_a, s_b = s0.copy(), s0.copy()
        t0 = drive_kernel(i[0], i[1], psi[0], psi[1], w, t_cmd, dvec, s_a, u0)
        ir, pr = r @ i, r @ psi
        t1 = drive_kernel(ir[0], ir[1], pr[0], pr[1], w, t_cmd, dvec, s_b, u1)
        assert t1 == pytest.approx(t0, rel=1e-12)
        np.testing.assert_allclose(u1, r @ u0, rtol=1e-9, atol=1e-9 * np.abs(u0).max())
        np.testing.assert_allclose(s_b, s_a, rtol=1e-9, atol=1e-9)
        assert np.hypot(*u0) <= pre.drive.max_voltage * (1 + 1e-12)
