"""Named parameter presets: ``paper`` (the paper's values, reconciled) and ``traction`` (locomotive class).

``paper``
    Table 2 motor and drivetrain, the paper's contact values (F_N = 60 kN, G, a, b, C11) and Table 1
    conditions verbatim; a 400 V, 50 Hz supply; the paper's Q and R at 1 ms. The vehicle runs at a
    constant **4.5 m/s**, since 50 Hz with n_p = 3 turns the wheel at 4.75 m/s, not the 15 m/s the paper
    quotes (which stays for the adhesion curves alone). The Table 2 motor (breakdown torque about
    110 N m) cannot reach any adhesion peak of the 60 kN wheel (147 N m at the shaft on very-low rail):
    on ``paper`` the wheel never slips. It is the preset of the estimator experiments; re-adhesion
    control needs ``traction``. Its torque drive (for the low-speed experiment): rated rotor flux 0.95 Wb,
    30 A, 100 N m, 650 V DC link, 1 ms sampling.

``traction``
    A locomotive-class axle (about 850 kW) on the paper's wheel, gear and contact. Motor: the Modelica
    Buildings ``IM_200HP_400V_50Hz`` machine scaled per unit to 1100 V, 105 Hz, 2 pole pairs (R_s 0.0886,
    R_r 0.0497 Ohm, L_s = L_r 23.9 mH, L_m 23.5 mH, J_m 0.77 kg m^2; base speed 14.95 m/s at the wheel).
    Drive: 1000 A, rated flux 1.3 Wb, 3.6 kN m, 850 kW, 1800 V DC link, 2 kHz sampling, 80 Hz current
    loops: the available torque exceeds the dry adhesion limit at the shaft by at least 20 % at every speed
    up to base speed (a test checks it). Explicit wheelset inertia J_wheel = 82.9 kg m^2 (J_eqv 1.47 kg
    m^2); dynamic vehicle, 50 t per driven axle, Davis resistance A = 600 N, B = 20 N s/m,
    C = 1.2 N s^2/m^2.

The derivations (the per-unit scaling, the torque margin, the wheelset inertia, the EKF's Q at 2 kHz) are
in the documentation's design document, section "Presets" (docs/design.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from railgym.physics.contact import ContactParams
from railgym.physics.drive import TorqueDriveParams
from railgym.physics.drivetrain import DrivetrainParams
from railgym.physics.motor import MotorParams
from railgym.physics.plant import PlantParams
from railgym.physics.rail import RailSchedule
from railgym.physics.supply import SupplyParams
from railgym.physics.vehicle import VehicleParams

SQRT_2_3 = (2.0 / 3.0) ** 0.5


@dataclass(frozen=True)
class EstimatorSetup:
    """Estimator tuning and current-sensor noise of a preset.

    ``q_diag`` (6,) and ``r_diag`` (2,) are the diagonals of the discrete process and measurement noise
    covariances for the state [i_sa, i_sb, psi_ra, psi_rb, omega_m, T_L] at the drive's sampling period;
    ``sensor_noise_std`` [A] is the standard deviation of the simulated current-sensor noise (R's square
    root, so the filter's R is the truth); ``p0_diag`` the initial covariance.
    """

    q_diag: tuple[float, ...]
    r_diag: tuple[float, float]
    sensor_noise_std: float
    p0_diag: tuple[float, ...]


@dataclass(frozen=True)
class Preset:
    """A complete parameter set: plant, torque drive, sinusoidal supply, a default rail schedule and the
    estimator's tuning."""

    name: str
    plant: PlantParams
    drive: TorqueDriveParams
    supply: SupplyParams
    schedule: RailSchedule
    estimator: EstimatorSetup


def paper() -> Preset:
    motor = MotorParams.paper()
    plant = PlantParams(
        motor=motor,
        drivetrain=DrivetrainParams.paper(),
        contact=ContactParams.paper(),
        vehicle=VehicleParams(mode="constant", speed=4.5),
        substep=1e-4,
    )
    drive = TorqueDriveParams(
        motor=motor, sample_period=1e-3, flux_ref=0.95, current_limit=30.0, dc_link_voltage=650.0,
        torque_limit=100.0, power_limit=10e3, base_speed=100.0, current_bandwidth=250.0,
    )
    supply = SupplyParams(amplitude=400.0 * SQRT_2_3, frequency=50.0, sample_period=1e-3)
    # The paper's Q and R (Results section), its 1 ms sampling.
    est = EstimatorSetup(
        q_diag=tuple(v * 0.099 for v in (3.88e-7, 1.00e-12, 1.39e-16, 1.42e-16, 1.85e-10, 1.85e-3)),
        r_diag=(3.39e-4 * 2, 3.39e-4 * 2),
        sensor_noise_std=(3.39e-4 * 2) ** 0.5,
        p0_diag=(1e-2, 1e-2, 1e-4, 1e-4, 1.0, 10.0),
    )
    return Preset("paper", plant, drive, supply, RailSchedule.paper(), est)


def traction() -> Preset:
    motor = MotorParams(r_s=0.0886, r_r=0.0497, l_s=23.9e-3, l_r=23.9e-3, l_m=23.5e-3, n_p=2)
    plant = PlantParams(
        motor=motor,
        drivetrain=DrivetrainParams(n_i=7.5, r=0.34, j_m=0.77, j_g=8.0, j_x=1.6, j_w_r=15.0, j_w_l=15.0,
                                    c_v=0.04),
        contact=ContactParams.paper(),
        vehicle=VehicleParams(mode="dynamic", speed=10.0, mass=50_000.0, davis_a=600.0, davis_b=20.0,
                              davis_c=1.2),
        substep=1.25e-4,
    )
    drive = TorqueDriveParams(
        motor=motor, sample_period=5e-4, flux_ref=1.3, current_limit=1000.0, dc_link_voltage=1800.0,
        torque_limit=3600.0, power_limit=850e3, base_speed=320.0, current_bandwidth=2 * 3.141592653589793 * 80,
    )
    supply = SupplyParams(amplitude=1100.0 * SQRT_2_3, frequency=105.0, ramp_time=0.0, sample_period=5e-4)
    # Current sensors: 2.6 A rms noise (0.26 % of the 1000 A limit, the paper's relative level). Q was
    # tuned at 2 kHz on the dry_to_very_low scenario by a grid over the T_L, speed and current entries
    # (q_TL 10..1e4, q_w 1e-4..1, q_i 1..10): q_TL = 10 N^2 m^2 per sample gave the lowest T_L error both in
    # steady state (about 2 N m mean absolute) and through the slip (the estimate follows a 1.6 kN m
    # collapse of T_L within about 30 ms); larger q_TL only adds noise.
    est = EstimatorSetup(
        q_diag=(10.0, 10.0, 1e-8, 1e-8, 1e-2, 10.0),
        r_diag=(2.6**2, 2.6**2),
        sensor_noise_std=2.6,
        p0_diag=(10.0, 10.0, 1e-3, 1e-3, 1.0, 1e4),
    )
    return Preset("traction", plant, drive, supply, RailSchedule.paper(), est)


PRESETS = {"paper": paper, "traction": traction}


def get_preset(name: str) -> Preset:
    """A preset by name: one of ``PRESETS``."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {tuple(PRESETS)}, got {name!r}")
    return PRESETS[name]()
