"""The traction plant: motor, drivetrain, Polach contact, vehicle, rail conditions, drives."""

from railgym.physics.contact import (
    CONDITIONS,
    CONDITIONS_POLACH2005,
    ContactParams,
    PolachCondition,
    peak,
    polach_force,
)
from railgym.physics.drive import TorqueDriveParams
from railgym.physics.drivetrain import DrivetrainParams
from railgym.physics.motor import MotorParams
from railgym.physics.plant import PlantParams
from railgym.physics.rail import RailSchedule, Segment
from railgym.physics.simulation import Simulator
from railgym.physics.supply import SupplyParams
from railgym.physics.vehicle import VehicleParams

__all__ = [
    "CONDITIONS", "CONDITIONS_POLACH2005", "ContactParams", "PolachCondition", "peak", "polach_force",
    "TorqueDriveParams", "DrivetrainParams", "MotorParams", "PlantParams", "RailSchedule", "Segment",
    "Simulator", "SupplyParams", "VehicleParams",
]
