"""Vehicle longitudinal dynamics for one driven axle.

Two modes:

- ``"constant"``: the vehicle speed V is held at ``speed`` (the paper: V = 15 m/s); the axle rolls against
  an infinitely heavy vehicle, as on a roller rig.
- ``"dynamic"``: ``M dV/dt = 2 F_a - R(V) - M g sin(theta)`` with ``M`` the mass per driven axle (train
  mass / number of driven axles), Davis resistance ``R(V) = A tanh(V / v_s) + B V + C V |V|`` and grade
  ``theta`` (positive uphill). The ``tanh`` (``v_s = 0.05 m/s``) makes the constant Davis term change
  sign smoothly through standstill instead of chattering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from railgym._validation import check_choice, check_finite, check_nonnegative, check_positive, check_range

MODES = ("constant", "dynamic")
GRAVITY = 9.80665  # [m/s^2]
DAVIS_SMOOTHING_SPEED = 0.05  # [m/s]


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    """Vehicle parameters per driven axle, SI units.

    | field | unit | meaning |
    |---|---|---|
    | mode | - | "constant" or "dynamic" |
    | speed | m/s | the held speed ("constant") or the initial speed ("dynamic") |
    | mass | kg | mass per driven axle (only "dynamic") |
    | davis_a | N | Davis constant term |
    | davis_b | N s/m | Davis linear term |
    | davis_c | N s^2/m^2 | Davis quadratic (aerodynamic) term |
    | grade | rad | track grade, positive uphill, |grade| < 0.1 |
    """

    mode: str = "constant"
    speed: float = 15.0
    mass: float = 12_000.0
    davis_a: float = 0.0
    davis_b: float = 0.0
    davis_c: float = 0.0
    grade: float = 0.0

    def __post_init__(self) -> None:
        owner = "VehicleParams"
        check_choice(owner, "mode", self.mode, MODES)
        check_range(owner, "speed", self.speed, -100.0, 100.0)
        check_positive(owner, "mass", self.mass)
        for name in ("davis_a", "davis_b", "davis_c"):
            check_nonnegative(owner, name, getattr(self, name))
        check_finite(owner, "grade", self.grade)
        check_range(owner, "grade", self.grade, -0.1, 0.1)

    @property
    def dynamic(self) -> bool:
        return self.mode == "dynamic"

    def resistance(self, v):
        """Davis running resistance R(V) [N], odd in V."""
        v = np.asarray(v, dtype=float)
        r = self.davis_a * np.tanh(v / DAVIS_SMOOTHING_SPEED) + self.davis_b * v + self.davis_c * v * np.abs(v)
        return r if r.ndim else float(r)

    @property
    def grade_force(self) -> float:
        """``M g sin(theta)`` [N]."""
        return self.mass * GRAVITY * math.sin(self.grade)
