"""Gearbox and rigid wheelset: paper eqs (15)-(19).

    omega_w = omega_m / n_i                         (16)
    T_L     = 2 r F_a / n_i                         (18)  (two wheels, F_a per wheel)
    J_eqv   = J_m + (J_g + J_x + J_wR + J_wL)/n_i^2 (19)

The shafts and the gear mesh are rigid and lossless (no backlash, no torsional mode), as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

from railgym._validation import check_nonnegative, check_positive


@dataclass(frozen=True, kw_only=True)
class DrivetrainParams:
    """Gearbox, wheelset and mechanical losses, SI units.

    | field | symbol | unit | meaning |
    |---|---|---|---|
    | n_i | n_i | - | gear reduction ratio (motor speed / wheel speed) |
    | r | r | m | wheel rolling radius |
    | j_m | J_m | kg m^2 | motor rotor (motor side) |
    | j_g | J_g | kg m^2 | gearbox, referred to the axle (wheel side) |
    | j_x | J_x | kg m^2 | axle (wheel side) |
    | j_w_r, j_w_l | J_wR, J_wL | kg m^2 | right and left wheel (wheel side) |
    | c_v | C_v | N m s/rad | viscous friction at the motor shaft |
    """

    n_i: float
    r: float
    j_m: float
    j_g: float = 0.0
    j_x: float = 0.0
    j_w_r: float = 0.0
    j_w_l: float = 0.0
    c_v: float = 0.0

    def __post_init__(self) -> None:
        owner = "DrivetrainParams"
        check_positive(owner, "n_i", self.n_i)
        check_positive(owner, "r", self.r)
        check_positive(owner, "j_m", self.j_m)
        for name in ("j_g", "j_x", "j_w_r", "j_w_l", "c_v"):
            check_nonnegative(owner, name, getattr(self, name))

    @classmethod
    def paper(cls) -> DrivetrainParams:
        """Table 2: n_i = 7.5, r = 0.34 m, J_eqv = 0.07 kg m^2, C_v = 0.015 N m s/rad.

        The paper gives only the lumped J_eqv, so it is carried here as ``j_m`` with the wheel-side terms
        zero; ``j_eqv`` is then exactly Table 2's 0.07 kg m^2 (3.94 kg m^2 referred to the wheel).
        """
        return cls(n_i=7.5, r=0.34, j_m=0.07, c_v=0.015)

    @property
    def j_eqv(self) -> float:
        """Equivalent inertia at the motor shaft, eq. (19) [kg m^2]."""
        return self.j_m + (self.j_g + self.j_x + self.j_w_r + self.j_w_l) / self.n_i**2

    @property
    def j_wheel(self) -> float:
        """Equivalent inertia referred to the axle, ``J_eqv n_i^2`` [kg m^2]."""
        return self.j_eqv * self.n_i**2

    def wheel_speed(self, omega_m):
        """Wheel angular speed [rad/s] from the motor speed, eq. (16)."""
        return omega_m / self.n_i

    def load_torque(self, adhesion_force):
        """Load torque at the motor shaft [N m] from the adhesion force per wheel [N], eq. (18)."""
        return 2.0 * self.r * adhesion_force / self.n_i

    def adhesion_force(self, load_torque):
        """Adhesion force per wheel [N] from the load torque at the motor shaft [N m], eq. (18) inverted."""
        return self.n_i * load_torque / (2.0 * self.r)
