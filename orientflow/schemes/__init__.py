"""Discretisation schemes of the steady march, and the driver that runs them."""

from orientflow.schemes.base import Scheme, StepResult
from orientflow.schemes.march import SCHEMES, SolverError, make_scheme, solve

__all__ = ["SCHEMES", "Scheme", "SolverError", "StepResult", "make_scheme", "solve"]
