"""Solvers of the beam's equations of motion, beside the element (pipeline.ancf): the generalized-alpha
scheme and its compiled step loop (forward simulation and partially constrained inverse in one),
static equilibrium with sensitivities, the banded Newton matrix and time-table resampling.

Stages (pipeline.dynamics, pipeline.pressure) call these; nothing here knows plans or files.
"""

from ..errors import ConvergenceError
from .forward import DynamicSolution, Loads, Prescribed, integrate
from .scheme import GeneralizedAlpha
from .static import StaticSolution, equilibrium_sensitivity, solve_static
from .tables import interpolate_rows

__all__ = [
    "ConvergenceError", "DynamicSolution", "GeneralizedAlpha", "Loads", "Prescribed", "StaticSolution",
    "equilibrium_sensitivity", "integrate", "interpolate_rows", "solve_static",
]
