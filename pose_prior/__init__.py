"""The learned transition-pose prior (paper, section 5): skeleton-agnostic KNN over transition
features, and a persistent SQLite store grown from accepted poses. Works on plain arrays and
imports nothing from ``sketchmotion`` or ``widgets``."""
from .features import BOUNDS, FEATURES, MASS_POINTS, POSES, FeatureError, feature_vector, scale
from .prior import PosePrior, Suggestion
from .scaling import rescale
from .store import Example, PoseStore, StoreError, StoreUnavailable, default_path

__all__ = ["BOUNDS", "FEATURES", "MASS_POINTS", "POSES", "Example", "FeatureError", "PosePrior", "PoseStore",
           "StoreError", "StoreUnavailable", "Suggestion", "default_path", "feature_vector", "rescale", "scale"]
