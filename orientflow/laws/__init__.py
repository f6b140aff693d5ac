"""Parameter laws: ``(r_g, A) -> (lam, psi)``.  A new law is one subclass of :class:`Law`
and one YAML file in ``conf/law/`` naming it as ``_target_``."""

from orientflow.laws.base import Law, Parameter
from orientflow.laws.linear_zeta import LinearZeta
from orientflow.laws.nadler import Nadler

__all__ = ["Law", "LinearZeta", "Nadler", "Parameter"]
