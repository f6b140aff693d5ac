"""Optimizers: minimise an objective over a law's bounded parameters.

Every optimizer is one subclass of :class:`Optimizer` and one YAML file in
``conf/optimizer/`` naming it as ``_target_``; ``OPTIMIZERS`` maps names to classes.
"""

from orientflow.optimizers.base import Evaluations, OptimizationResult, Optimizer
from orientflow.optimizers.cma import CMA
from orientflow.optimizers.least_squares import LeastSquares
from orientflow.optimizers.nelder_mead import NelderMead

OPTIMIZERS: dict[str, type[Optimizer]] = {cls.name: cls
                                          for cls in (NelderMead, CMA, LeastSquares)}

__all__ = ["CMA", "OPTIMIZERS", "Evaluations", "LeastSquares", "NelderMead",
           "OptimizationResult", "Optimizer"]
