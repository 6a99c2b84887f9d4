"""The spacetime problem as data (sections 6-8), its builder from a sketch, and the torch evaluator."""
from .build import DEFAULT_WEIGHTS, build_problem, initial_params, sole_points
from .terms import (GRAVITY, BallLimit, CenterOfPressure, ContactPoint, CurveEnd, CurveShape, FlightAngularMomentum, FlightCOM, FlightMomentum, FlightSpin, GroundClearance,
                    GroundMomentum, Keyframe, Objective, Problem, QuaternionNorm, SegmentRotation)
from .torch_eval import Evaluation, curve, evaluate, term_sizes

__all__ = ["DEFAULT_WEIGHTS", "GRAVITY", "BallLimit", "CenterOfPressure", "ContactPoint", "CurveEnd", "CurveShape", "Evaluation", "FlightAngularMomentum",
           "FlightCOM", "FlightMomentum", "FlightSpin", "GroundClearance", "GroundMomentum", "Keyframe", "Objective", "Problem", "QuaternionNorm",
           "SegmentRotation",
           "build_problem",
           "curve", "evaluate", "initial_params", "sole_points", "term_sizes"]
