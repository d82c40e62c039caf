"""State estimation on the traction motor: the paper's sixth-order EKF and UKF, the adhesion force from
the estimated load torque, and the current sensors.

* ``EKF``, ``UKF``: Python front ends (``step``, ``run``, ``reset``, ``x``, ``P``, ``recoveries``,
  ``diagnostics``) over compiled kernels that other numba code calls directly (``ekf_step_kernel``,
  ``ukf_step_kernel``, their ``_batch`` and ``_run`` versions).
* ``railgym.estimation.model``: the six-state model ``f(x, u)`` and its Jacobian, RK4 or Euler.
* ``adhesion_force_estimate``: F_a = n_i T_L / (2 r), eq. (18), with its standard deviation.
* ``CurrentSensor``, ``current_sensor_kernel``: noisy, offset, quantised stator currents.
* ``railgym.estimation.health``: divergence detection and re-initialisation (``health_step_kernel``).
* ``railgym.estimation.consistency``: NEES / NIS Monte Carlo tests; ``railgym.estimation.pcrlb``: the
  posterior Cramér-Rao bound.
"""

from railgym.estimation._filter import DEFAULT_P0, DEFAULT_X0, PAPER_Q, PAPER_R
from railgym.estimation.adhesion import AdhesionEstimate, adhesion_force, adhesion_force_estimate, adhesion_kernel
from railgym.estimation.ekf import (
    EKF,
    ekf_run_kernel,
    ekf_step_batch_kernel,
    ekf_step_batch_parallel_kernel,
    ekf_step_kernel,
    ekf_step_work_kernel,
)
from railgym.estimation.health import default_limits, health_step_kernel, new_monitor, preset_limits
from railgym.estimation.model import DISCRETISATIONS, STATE_NAMES, STATE_UNITS, transition, transition_jacobian
from railgym.estimation.sensors import CurrentSensor, current_sensor_kernel, draw_current_noise
from railgym.estimation.ukf import (
    UKF,
    merwe_weights,
    ukf_run_kernel,
    ukf_step_batch_kernel,
    ukf_step_batch_parallel_kernel,
    ukf_step_kernel,
    ukf_step_work_kernel,
)

__all__ = [
    "EKF", "UKF", "PAPER_Q", "PAPER_R", "DEFAULT_X0", "DEFAULT_P0", "DISCRETISATIONS", "STATE_NAMES", "STATE_UNITS",
    "transition", "transition_jacobian", "merwe_weights",
    "ekf_step_kernel", "ekf_step_work_kernel", "ekf_step_batch_kernel", "ekf_step_batch_parallel_kernel",
    "ekf_run_kernel",
    "ukf_step_kernel", "ukf_step_work_kernel", "ukf_step_batch_kernel", "ukf_step_batch_parallel_kernel",
    "ukf_run_kernel",
    "AdhesionEstimate", "adhesion_force", "adhesion_force_estimate", "adhesion_kernel",
    "CurrentSensor", "current_sensor_kernel", "draw_current_noise",
    "health_step_kernel", "default_limits", "preset_limits", "new_monitor",
]
