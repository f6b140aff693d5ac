"""Parameter laws: declared inputs (``r_g``, ``A`` and its invariants, the local
kinematics) -> ``(lam, psi)``.  A new law is one subclass of :class:`Law` and one YAML file
in ``conf/law/`` naming it as ``_target_`` (or a plugin package: ``orientflow-law new``).

The laws other than Nadler's (the default) are imported on first use (PEP 562
``__getattr__``): a run solves with one law, and importing the other three with the package
costs about 1.4 ms of CPU.
"""

import importlib
from typing import TYPE_CHECKING, Any

from orientflow.laws.base import Law, Parameter
from orientflow.laws.inputs import INPUTS, FlowRow, LawInputs, UndeclaredInputError
from orientflow.laws.nadler import Nadler

if TYPE_CHECKING:
    from orientflow.laws.flow_type import FlowType
    from orientflow.laws.linear_zeta import LinearZeta
    from orientflow.laws.spline import Spline

__all__ = ["INPUTS", "FlowRow", "FlowType", "Law", "LawInputs", "LinearZeta", "Nadler",
           "Parameter", "Spline", "UndeclaredInputError"]

# name -> the module that defines it (tests/test_lazy_imports.py checks each resolves).
ON_FIRST_USE = {"FlowType": "orientflow.laws.flow_type",
                "LinearZeta": "orientflow.laws.linear_zeta", "Spline": "orientflow.laws.spline"}


def __getattr__(name: str) -> Any:
    if name in ON_FIRST_USE:
        return getattr(importlib.import_module(ON_FIRST_USE[name]), name)
    raise AttributeError(f"module 'orientflow.laws' has no attribute {name!r}")
