"""Parameter laws: declared inputs (``r_g``, ``A`` and its invariants, the local
kinematics) -> ``(lam, psi)``.  A new law is one subclass of :class:`Law` and one YAML file
in ``conf/law/`` naming it as ``_target_`` (or a plugin package: ``orientflow-law new``)."""

from orientflow.laws.base import Law, Parameter
from orientflow.laws.flow_type import FlowType
from orientflow.laws.inputs import INPUTS, FlowRow, LawInputs, UndeclaredInputError
from orientflow.laws.linear_zeta import LinearZeta
from orientflow.laws.nadler import Nadler
from orientflow.laws.spline import Spline

__all__ = ["INPUTS", "FlowRow", "FlowType", "Law", "LawInputs", "LinearZeta", "Nadler",
           "Parameter", "Spline", "UndeclaredInputError"]
