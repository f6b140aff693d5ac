"""Optimisers: minimise an objective over a law's bounded parameters.

Every optimiser is one subclass of :class:`Optimizer` and one YAML file in
``conf/optimizer/`` naming it as ``_target_``; ``OPTIMIZERS`` maps names to classes.
"""

from orientflow.optimisers.base import Evaluations, OptimizationResult, Optimizer
from orientflow.optimisers.cma import CMA
from orientflow.optimisers.nelder_mead import NelderMead

OPTIMIZERS: dict[str, type[Optimizer]] = {cls.name: cls for cls in (NelderMead, CMA)}

__all__ = ["CMA", "OPTIMIZERS", "Evaluations", "NelderMead", "OptimizationResult", "Optimizer"]
