"""Bad input: every parameter dataclass and front end rejects non-physical values at construction with a
ValueError naming the field (and the allowed range where there is one)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from railgym._validation import from_mapping
from railgym.physics.contact import ContactParams, PolachCondition
from railgym.physics.drive import TorqueDriveParams
from railgym.physics.drivetrain import DrivetrainParams
from railgym.physics.motor import MotorParams, derivative, jacobian
from railgym.physics.plant import PlantParams
from railgym.physics.rail import RailSchedule, Segment
from railgym.physics.simulation import Simulator
from railgym.physics.supply import SupplyParams
from railgym.physics.vehicle import VehicleParams
from railgym.presets import get_preset, paper, traction

NAN, INF = float("nan"), float("inf")
MOTOR = dict(r_s=1.54, r_r=1.294, l_s=0.1004, l_r=0.0969, l_m=0.0915, n_p=3)
DRIVETRAIN = dict(n_i=7.5, r=0.34, j_m=0.07, j_g=1.0, j_x=1.0, j_w_r=1.0, j_w_l=1.0, c_v=0.015)
CONDITION = dict(mu_0=0.55, k_a=1.0, k_s=0.4, d=0.6, b=0.4)
SUPPLY = dict(amplitude=326.6, frequency=50.0, ramp_time=1.0, boost_voltage=10.0, rated_frequency=50.0,
              sample_period=1e-3)


def _drive(**kw):
    base = dict(motor=MotorParams.paper(), sample_period=1e-3, flux_ref=0.95, current_limit=30.0,
                dc_link_voltage=650.0, torque_limit=100.0, power_limit=10e3, base_speed=100.0,
                current_bandwidth=250.0)
    base.update(kw)
    return TorqueDriveParams(**base)


def test_valid_baselines_construct():
    MotorParams(**MOTOR)
    DrivetrainParams(**DRIVETRAIN)
    PolachCondition(**CONDITION)
    SupplyParams(**SUPPLY)
    ContactParams()
    VehicleParams(mode="dynamic", davis_a=1.0, davis_b=1.0, davis_c=1.0, grade=0.01)
    _drive()


BAD_FIELDS = [
    # (class, valid kwargs, field, bad values)
    (MotorParams, MOTOR, "r_s", [-1.54, 0.0, NAN, INF, "1.5", None]),
    (MotorParams, MOTOR, "r_r", [-1.0, 0.0, NAN]),
    (MotorParams, MOTOR, "l_s", [-0.1, 0.0, INF]),
    (MotorParams, MOTOR, "l_r", [-0.1, 0.0]),
    (MotorParams, MOTOR, "l_m", [-0.09, 0.0, NAN]),
    (MotorParams, MOTOR, "n_p", [0, -2, 1.5, 3.0, True, "3"]),
    (DrivetrainParams, DRIVETRAIN, "n_i", [0.0, -7.5, NAN]),
    (DrivetrainParams, DRIVETRAIN, "r", [0.0, -0.34, INF]),
    (DrivetrainParams, DRIVETRAIN, "j_m", [0.0, -0.07, NAN]),
    (DrivetrainParams, DRIVETRAIN, "j_g", [-1.0, NAN]),
    (DrivetrainParams, DRIVETRAIN, "j_x", [-1.0]),
    (DrivetrainParams, DRIVETRAIN, "j_w_r", [-15.0]),
    (DrivetrainParams, DRIVETRAIN, "j_w_l", [-15.0]),
    (DrivetrainParams, DRIVETRAIN, "c_v", [-0.015, INF]),
    (PolachCondition, CONDITION, "mu_0", [0.0, -0.1, 2.5, NAN]),
    (PolachCondition, CONDITION, "k_a", [0.0, 1.5, -1.0]),
    (PolachCondition, CONDITION, "k_s", [0.0, -0.4, NAN]),
    (PolachCondition, CONDITION, "d", [0.0, 1.2, -0.1]),
    (PolachCondition, CONDITION, "b", [-0.4, NAN, 1e3]),
    (ContactParams, {}, "f_n", [0.0, -60e3, NAN]),
    (ContactParams, {}, "g", [0.0, -8.4e10]),
    (ContactParams, {}, "a", [0.0, -1e-3]),
    (ContactParams, {}, "b", [0.0, -1e-3]),
    (ContactParams, {}, "c11", [0.0, -4.12]),
    (ContactParams, {}, "v_reg", [0.0, -0.1, INF]),
    (ContactParams, {}, "formulation", ["polach", "", None]),
    (VehicleParams, {}, "mode", ["static", "Dynamic", None]),
    (VehicleParams, {}, "speed", [NAN, 150.0, -150.0]),
    (VehicleParams, {}, "mass", [0.0, -1.0, NAN]),
    (VehicleParams, {}, "davis_a", [-1.0]),
    (VehicleParams, {}, "davis_b", [-1.0]),
    (VehicleParams, {}, "davis_c", [-1.0, NAN]),
    (VehicleParams, {}, "grade", [0.2, -0.2, NAN]),
    (SupplyParams, SUPPLY, "amplitude", [0.0, -326.6, NAN]),
    (SupplyParams, SUPPLY, "frequency", [0.0, -50.0, INF]),
    (SupplyParams, SUPPLY, "ramp_time", [-1.0, NAN]),
    (SupplyParams, SUPPLY, "boost_voltage", [-1.0, 400.0]),
    (SupplyParams, SUPPLY, "rated_frequency", [-50.0]),
    (SupplyParams, SUPPLY, "sample_period", [0.0, -1e-3]),
    (PlantParams, {}, "substep", [0.0, -1e-4, 1e-9, 0.1, NAN]),
]


@pytest.mark.parametrize(("cls", "valid", "field", "values"), BAD_FIELDS,
                         ids=[f"{c.__name__}.{f}" for c, _, f, _ in BAD_FIELDS])
def test_dataclass_rejects_bad_field(cls, valid, field, values):
    cls(**valid)  # the baseline is valid
    for value in values:
        with pytest.raises(ValueError, match=field) as info:
            cls(**{**valid, field: value})
        msg = str(info.value)
        assert cls.__name__ in msg
        assert "must" in msg  # states the allowed range or set


def test_motor_rejects_unphysical_coupling():
    """L_m^2 >= L_s L_r means a leakage coefficient sigma <= 0."""
    for l_m in (math.sqrt(0.1004 * 0.0969), 0.1, 0.2):
        with pytest.raises(ValueError, match="l_m"):
            MotorParams(**{**MOTOR, "l_m": l_m})


def test_polach_rejects_k_s_above_k_a():
    with pytest.raises(ValueError, match="k_s"):
        PolachCondition(**{**CONDITION, "k_a": 0.3, "k_s": 0.4})
    PolachCondition(**{**CONDITION, "k_a": 0.4, "k_s": 0.4})  # equality is allowed (k_S <= k_A)


@pytest.mark.parametrize(("field", "value"), [
    ("sample_period", 0.0), ("sample_period", -1e-3), ("sample_period", 0.1), ("sample_period", NAN),
    ("flux_ref", 0.0), ("flux_ref", -1.0), ("current_limit", 0.0), ("current_limit", -30.0),
    ("dc_link_voltage", 0.0), ("torque_limit", -1.0), ("power_limit", 0.0), ("base_speed", -100.0),
    ("current_bandwidth", 0.0), ("current_bandwidth", 600.0), ("current_bandwidth", INF),
])
def test_drive_rejects_bad_field(field, value):
    with pytest.raises(ValueError, match=field):
        _drive(**{field: value})


def test_drive_rejects_current_limit_below_magnetising_current_and_non_motor():
    # flux_ref / l_m = 0.95 / 0.0915 = 10.4 A
    with pytest.raises(ValueError, match="current_limit"):
        _drive(current_limit=10.0)
    with pytest.raises(ValueError, match="motor"):
        _drive(motor=MOTOR)


def test_contact_condition_names_and_segments():
    with pytest.raises(ValueError, match="icy"):
        RailSchedule.constant("icy")
    with pytest.raises(ValueError, match="mu"):
        RailSchedule.from_segments([(0.0, {"mu": 0.3})])
    with pytest.raises(ValueError, match="start"):
        Segment(NAN, "dry")


@pytest.mark.parametrize(("segments", "kw", "match"), [
    ((), {}, "segments"),
    (((0.0, "dry"), (5.0, "wet"), (5.0, "low")), {}, "increasing"),
    (((0.0, "dry"), (5.0, "wet"), (3.0, "low")), {}, "increasing"),
    (((1.0, "dry"), (5.0, "wet")), {}, "first segment"),
    (((0.0, "dry"), (5.0, "wet"), (6.0, "low")), {"transition": 2.0}, "transition"),
    (((0.0, "dry"),), {"transition": -1.0}, "transition"),
    (((0.0, "dry"),), {"axis": "distance"}, "axis"),
])
def test_schedule_rejects_bad_ordering_and_options(segments, kw, match):
    with pytest.raises(ValueError, match=match):
        RailSchedule(tuple(Segment(s, c) for s, c in segments), **kw)


def test_patch_rejects_bad_geometry():
    with pytest.raises(ValueError, match="start"):
        RailSchedule.patch(start=0.0)
    with pytest.raises(ValueError, match="length"):
        RailSchedule.patch(length=-5.0)


def test_plant_accepts_dicts_and_rejects_unknown_fields():
    p = PlantParams(motor=MOTOR, drivetrain=DRIVETRAIN, contact={"f_n": 50e3}, vehicle={"speed": 10.0})
    assert p.motor == MotorParams(**MOTOR) and p.contact.f_n == 50e3 and p.vehicle.speed == 10.0
    with pytest.raises(ValueError, match="unknown field"):
        PlantParams(motor={**MOTOR, "R_s": 1.0})
    with pytest.raises(ValueError, match="r_s"):
        PlantParams(motor={**MOTOR, "r_s": -1.0})
    with pytest.raises(ValueError, match="PlantParams.vehicle"):
        PlantParams(vehicle=3.0)
    with pytest.raises(ValueError, match="MotorParams"):
        from_mapping(MotorParams, [1, 2, 3], "MotorParams")


def test_motor_functions_reject_bad_shapes_and_pack_values():
    m = MotorParams.paper()
    with pytest.raises(ValueError, match="x"):
        derivative(np.zeros(6), np.zeros(2), 0.0, m)
    with pytest.raises(ValueError, match="u_ab"):
        derivative(np.zeros(5), np.zeros(3), 0.0, m)
    with pytest.raises(ValueError, match="x"):
        jacobian(np.zeros(4), m)
    with pytest.raises(ValueError, match="j_eqv"):
        m.pack(0.0, 0.0)
    with pytest.raises(ValueError, match="c_v"):
        m.pack(0.07, -1.0)


def test_get_preset_rejects_unknown_name():
    with pytest.raises(ValueError, match="preset"):
        get_preset("metro")


# --------------------------------------------------------------------------------------------------
# Simulator front end.
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim():
    pre = paper()
    return Simulator(pre.plant, pre.schedule, drive=pre.drive, supply=pre.supply)


@pytest.mark.parametrize("duration", [1.5e-3, 0.0105, 0.0, -1.0, NAN, INF])
def test_simulator_rejects_duration_not_whole_samples(sim, duration):
    with pytest.raises(ValueError, match="duration"):
        sim.run_torque(10.0, duration=duration)
    with pytest.raises(ValueError, match="duration"):
        sim.run_supply(duration)


@pytest.mark.parametrize("cmd", [NAN, INF, -INF, [1.0, NAN, 2.0], np.array([0.0, INF])])
def test_simulator_rejects_non_finite_torque_commands(sim, cmd):
    t, x = sim.t, sim.x.copy()
    with pytest.raises(ValueError, match="t_cmd"):
        sim.run_torque(cmd, duration=0.002)
    assert sim.t == t and np.array_equal(sim.x, x)  # nothing ran


def test_simulator_rejects_missing_parts_and_bad_state(sim):
    pre = traction()
    with pytest.raises(ValueError, match="drive"):
        Simulator(pre.plant, supply=pre.supply).run_torque(0.0, duration=pre.drive.sample_period)
    with pytest.raises(ValueError, match="supply"):
        Simulator(pre.plant, drive=pre.drive).run_supply(pre.supply.sample_period)
    with pytest.raises(ValueError, match="duration"):
        sim.run_torque(10.0)
    with pytest.raises(ValueError, match="x0"):
        sim.reset(x0=np.zeros(6))
    with pytest.raises(ValueError, match="x0"):
        sim.reset(x0=np.r_[np.zeros(6), NAN])
    with pytest.raises(ValueError, match="t0"):
        sim.reset(t0=NAN)


def test_dataclasses_are_frozen():
    m = MotorParams.paper()
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.r_s = 2.0  # type: ignore[misc]
