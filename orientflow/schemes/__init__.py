"""Discretisation schemes of the steady march, and the driver that runs them."""

from orientflow.schemes.base import Scheme, StepResult
from orientflow.schemes.march import SCHEMES, SolverError, make_scheme, solve
from orientflow.schemes.options import SolveOptions

__all__ = ["SCHEMES", "Scheme", "SolveOptions", "SolverError", "StepResult", "make_scheme", "solve"]
