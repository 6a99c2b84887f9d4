"""Batched differentiable kinematics (torch float64): FK, COM, momentum, mass displacement."""
from .displacement import displacement_residuals, mass_displacement
from .fk import BodyStates, LevelStates, body_points, forward_kinematics, local_rotations, tables, world_states_by_level
from .mass_points import mass_points
from .momentum import (Moments, Momentum, body_coms, center_of_mass, continuous_quaternions,
                       finite_difference_qdot, interval_momentum, mass_moments, moment_tangents, momentum,
                       momentum_of_mass_points, motion_interval_momentum, motion_momentum, time_derivative)

__all__ = ["BodyStates", "LevelStates", "Moments", "Momentum", "body_coms", "body_points", "center_of_mass",
           "continuous_quaternions", "displacement_residuals", "finite_difference_qdot", "forward_kinematics",
           "interval_momentum", "local_rotations", "mass_displacement", "mass_moments", "mass_points",
           "moment_tangents", "momentum", "momentum_of_mass_points", "motion_interval_momentum", "motion_momentum", "tables",
           "time_derivative", "world_states_by_level"]
