"""Discretisation schemes of the steady march, and the driver that runs them."""

from orientflow.errors import SolverError
from orientflow.schemes.base import Scheme, StepResult
from orientflow.schemes.march import solve
from orientflow.schemes.options import SolveOptions
from orientflow.schemes.registry import SCHEMES, make_scheme

__all__ = ["SCHEMES", "Scheme", "SolveOptions", "SolverError", "StepResult", "make_scheme", "solve"]
