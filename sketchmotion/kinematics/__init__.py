"""Batched differentiable kinematics (torch float64): FK, COM, momentum, mass displacement."""
from .displacement import mass_displacement
from .fk import BodyStates, body_points, forward_kinematics, local_rotations, tables
from .momentum import (Momentum, body_coms, center_of_mass, continuous_quaternions,
                       finite_difference_qdot, momentum, motion_momentum, time_derivative)

__all__ = ["BodyStates", "Momentum", "body_coms", "body_points", "center_of_mass",
           "continuous_quaternions", "finite_difference_qdot", "forward_kinematics", "local_rotations",
           "mass_displacement", "momentum", "motion_momentum", "tables", "time_derivative"]
