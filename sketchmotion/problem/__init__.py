"""The spacetime problem as data (sections 6-8): its term kinds, its builder from a sketch, and
its evaluators (torch here, CasADi in :mod:`.casadi_eval`)."""
from .build import DEFAULT_WEIGHTS, build_problem, initial_params
from .terms import (GRAVITY, KINDS, BallLimit, CenterOfPressure, ContactPoint, CurveEnd, CurveShape, DofVelocity,
                    FlightAngularMomentum, FlightCOM, FlightMomentum, FlightSpin, GroundClearance, GroundMomentum,
                    Keyframe, MassDisplacement, Objective, Problem, QuaternionNorm, SegmentRotation, SketchCloseness,
                    SlidingPoint, StaticBalance, Term, curve, register)
from .torch_eval import Evaluation, evaluate, term_sizes

__all__ = ["DEFAULT_WEIGHTS", "GRAVITY", "KINDS", "BallLimit", "CenterOfPressure", "ContactPoint", "CurveEnd",
           "CurveShape", "DofVelocity", "Evaluation", "FlightAngularMomentum", "FlightCOM", "FlightMomentum",
           "FlightSpin", "GroundClearance", "GroundMomentum", "Keyframe", "MassDisplacement", "Objective", "Problem",
           "QuaternionNorm", "SegmentRotation", "SketchCloseness", "SlidingPoint", "StaticBalance", "Term", "build_problem", "curve",
           "evaluate", "initial_params", "register", "term_sizes"]
