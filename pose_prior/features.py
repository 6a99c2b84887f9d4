"""The transition feature vector of the paper's section 5.1 and the mass-point outputs.

Features (figure 5), SI units and radians: flight distance D, flight height H, previous flight
distance D', takeoff angle theta, landing angle phi, spin angle omega, foot speeds at takeoff
(d_r, d_l) and landing (h_r, h_l), average horizontal speed v. Distances between examples are
measured after scaling each feature by its natural bounds to [0, 1].

Outputs: three mass points (lower-body COM, upper-body COM, arms COM) relative to the centre of
support, for the takeoff and for the landing pose: an array (2, 3, 3) = (pose, point, xyz).
"""
from __future__ import annotations

import math

import numpy as np

FEATURES = ("flight_distance", "flight_height", "prev_flight_distance", "takeoff_angle", "landing_angle",
            "spin_angle", "takeoff_speed_right", "takeoff_speed_left", "landing_speed_right",
            "landing_speed_left", "horizontal_speed")
# natural bounds (lower, upper) of each feature: metres, radians, metres per second
BOUNDS = np.array([
    (0.0, 3.0), (0.0, 1.5), (0.0, 3.0), (-math.pi / 2, math.pi / 2), (-math.pi / 2, math.pi / 2),
    (-2 * math.pi, 2 * math.pi), (0.0, 6.0), (0.0, 6.0), (0.0, 6.0), (0.0, 6.0), (0.0, 10.0)])
POSES = ("takeoff", "landing")
MASS_POINTS = ("lower_body", "upper_body", "arms")
N_FEATURES = len(FEATURES)
OUTPUT_SHAPE = (len(POSES), len(MASS_POINTS), 3)


class FeatureError(ValueError):
    """A feature vector or mass-point array is malformed."""


def feature_vector(values) -> np.ndarray:
    """(11,) float64 from a mapping {name: value} (all names required) or a sequence."""
    if isinstance(values, dict):
        missing = [f for f in FEATURES if f not in values]
        unknown = [k for k in values if k not in FEATURES]
        if missing or unknown:
            raise FeatureError(f"features: missing {missing}, unknown {unknown}; expected {list(FEATURES)}")
        values = [values[f] for f in FEATURES]
    x = np.asarray(values, dtype=np.float64)
    if x.shape != (N_FEATURES,):
        raise FeatureError(f"a feature vector has {N_FEATURES} entries {FEATURES}, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise FeatureError(f"features must be finite, got {x}")
    return x


def mass_points(values) -> np.ndarray:
    m = np.asarray(values, dtype=np.float64)
    if m.shape != OUTPUT_SHAPE:
        raise FeatureError(f"mass points are {OUTPUT_SHAPE} (pose, point, xyz), got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise FeatureError("mass points must be finite")
    return m


def scale(x: np.ndarray) -> np.ndarray:
    """Features (..., 11) scaled by their natural bounds to [0, 1] (values outside are kept)."""
    lo, hi = BOUNDS[:, 0], BOUNDS[:, 1]
    return (np.asarray(x, dtype=np.float64) - lo) / (hi - lo)
