"""Indirect adaptive path following (Ch. 4): estimators (Sec. 4.1, variants) and controllers (Secs. 4.2, 4.3)."""

from mmctl.control.adaptive.controllers import (
    RADIUS_MODES,
    AdaptiveCircleController,
    AdaptiveConvexController,
    EstimatedCircleOutput,
)
from mmctl.control.adaptive.estimators import (
    ESTIMATOR_KINDS,
    PARAMETER_NAMES,
    GradientLaw,
    LeastSquaresLaw,
    ProjectionLaw,
    algebraic_radius,
    circle_regressor,
    gradient_rate,
    least_squares_rate,
    normalization,
    normalized_error,
    projected_gradient_rate,
)

__all__ = [
    "RADIUS_MODES",
    "AdaptiveCircleController",
    "AdaptiveConvexController",
    "EstimatedCircleOutput",
    "ESTIMATOR_KINDS",
    "PARAMETER_NAMES",
    "GradientLaw",
    "LeastSquaresLaw",
    "ProjectionLaw",
    "algebraic_radius",
    "circle_regressor",
    "gradient_rate",
    "least_squares_rate",
    "normalization",
    "normalized_error",
    "projected_gradient_rate",
]
