"""The term kinds of the spacetime problem, one home each (their data, torch rows, CasADi rows,
row layout and per-frame derivative), and the :class:`Problem` that lists them.

Equalities (rows = 0): keyframes, positional contact points, sliding points (on a line or
plane), the flight COM parabola, its momentum and constant angular momentum, the flight's rigid
spin reading, ground-stage momentum curves (figure 6) and their ends, unit quaternions.
Inequalities (rows >= 0): ground clearance, ball-joint limits, each body's turn per frame, the
curves' shape conditions, the support's push, the centre of pressure over the support.
Objectives: mass displacement from the sketch, DOF velocity, closeness to the sketch's DOFs,
static balance, and the soft forms of the constraint kinds.
"""
from ...kinematics.momentum import GRAVITY
from .base import KINDS, Term, kind_of, register
from .clearance import GroundClearance
from .contact import ContactPoint
from .force import SupportForce
from .flight import FlightAngularMomentum, FlightCOM, FlightMomentum
from .ground import CurveEnd, CurveShape, GroundMomentum, curve, curve_basis, curve_shape
from .joints import BallLimit, QuaternionNorm
from .keyframe import Keyframe
from .objectives import CorrectionVelocity, DofVelocity, MassDisplacement, Objective, SketchCloseness, StaticBalance
from .pressure import CenterOfPressure, pressure_rows
from .problem import Problem
from .sliding import SlidingPoint, across
from .spin import COS_FLOOR, SERIES_BELOW, FlightSpin, spin_tables, theta_over_sin, theta_over_sin_series
from .turns import SegmentRotation

__all__ = ["COS_FLOOR", "GRAVITY", "KINDS", "SERIES_BELOW", "BallLimit", "CenterOfPressure", "ContactPoint",
           "CorrectionVelocity", "CurveEnd", "CurveShape", "DofVelocity", "FlightAngularMomentum", "FlightCOM", "FlightMomentum",
           "FlightSpin", "GroundClearance", "GroundMomentum", "Keyframe", "MassDisplacement", "Objective",
           "Problem", "QuaternionNorm", "SegmentRotation", "SketchCloseness", "SlidingPoint", "StaticBalance", "SupportForce", "Term", "curve",
           "curve_basis", "curve_shape", "across", "kind_of", "pressure_rows", "register", "spin_tables", "theta_over_sin",
           "theta_over_sin_series"]
