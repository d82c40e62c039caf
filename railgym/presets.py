"""Named parameter presets: ``paper`` (the paper's values, reconciled) and ``traction`` (locomotive class).

``paper``
    Table 2 motor and drivetrain and the paper's contact values (F_N = 60 kN, G, a, b, C11, Table 1)
    verbatim. The printed paper is inconsistent in two ways (DESIGN-NOTES section 2); this preset
    resolves them as follows:

    * *Speed vs supply.* A 50 Hz supply with n_p = 3 has a synchronous speed of 104.7 rad/s, i.e. a wheel
      surface speed of 104.7 / 7.5 * 0.34 = 4.75 m/s, not V = 15 m/s. The preset keeps the 50 Hz,
      400 V supply (phase peak 326.6 V) and runs the vehicle in constant-speed mode at **V = 4.5 m/s**,
      where the motor runs at 99.3 rad/s (5.2 % slip, about 45 N m: the rated point of a 4-5 kW
      six-pole machine). V = 15 m/s is kept where the paper uses it for the contact alone: the
      adhesion curves of Fig. 3 (``polach_force(..., speed=15)``).
    * *Scale.* The Table 2 motor (breakdown torque about 110 N m at 400 V, 50 Hz) cannot carry the 60 kN
      wheel's adhesion torque at the shaft (at 4.5 m/s: 2286 N m dry, 1216 wet, 284 low, 147 very low,
      ``2 r F_max / n_i``). The preset keeps F_N = 60 kN and says so: on ``paper`` the wheel never
      passes the adhesion peak, the load torque is set by the motor's operating point, and the rail
      condition changes the creepage (by about 7 % between dry and very low) but hardly the torque.
      It is the preset for the paper's estimator experiments; re-adhesion control needs ``traction``.

    The torque drive of this preset (for the low-speed experiment) is sized on the same motor: rated
    rotor flux 0.95 Wb (the no-load flux at 400 V, 50 Hz), 30 A current limit, 100 N m torque limit,
    650 V DC link, 1 ms sampling as in the paper.

``traction``
    A locomotive-class axle (about 850 kW) on the paper's wheel, gear and contact, so that the motor can
    really slip the wheel. Motor: the Modelica Buildings library's ``IM_200HP_400V_50Hz`` machine scaled
    per unit (resistances by k_Z, inductances by k_Z f/f', inertia by k_S (omega/omega')^2) to 1100 V,
    105 Hz, 2 pole pairs with a power ratio of about 1.2 (DESIGN-NOTES section 5): R_s 0.0886, R_r
    0.0497 Ohm, L_s = L_r 23.9 mH, L_m 23.5 mH, J_m 0.77 kg m^2; synchronous speed 329.9 rad/s = a
    wheel surface speed of 14.95 m/s with n_i 7.5, r 0.34 m. Its equivalent-circuit breakdown torque at
    rated voltage and frequency is 2.88 kN m. Drive: 1000 A current limit, rated rotor flux 1.3 Wb,
    torque limit 3.6 kN m, power limit 850 kW, 1800 V DC link, 2 kHz sampling (a high-power inverter's
    rate; the paper samples at 1 kHz) with 80 Hz current-loop bandwidth. The available torque
    ``min(3600, 850e3 / omega_m)`` exceeds the dry adhesion limit ``2 r F_max(V) / n_i`` at the shaft by
    at least 20 % at every speed up to base speed (1.26 near standstill, where the limit tends to
    mu_0 F_N; 1.33 at 15 m/s with the motor at zero creepage, 2569 vs 1934 N m, and 1.16 at the peak's own
    creepage, where the motor already turns 14.5 % faster), which a test checks.

    Wheelset inertia, explicit (the paper gives only J_eqv): each wheel 15 kg m^2 (a 300 kg monobloc
    wheel of 0.68 m tread diameter, radius of gyration 0.22 m), axle 1.6 kg m^2 (400 kg, 0.18 m
    diameter), bull gear 8 kg m^2; with the motor referred to the axle (0.77 x 7.5^2 = 43.3 kg m^2)
    J_wheel = 82.9 kg m^2, J_eqv = 1.47 kg m^2. The creep time constant at 15 m/s is then about 6 ms
    (0.4 ms at 1 m/s). Vehicle: dynamic, 50 t per driven axle (an 80 t four-axle locomotive hauling
    120 t), Davis A = 600 N, B = 20 N s/m, C = 1.2 N s^2/m^2 (1170 N at 15 m/s).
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
