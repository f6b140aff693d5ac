"""The shipped schemes by name, and a scheme from its name."""

from __future__ import annotations

from typing import Any

from orientflow.errors import ConfigError
from orientflow.schemes.base import Scheme
from orientflow.schemes.explicit import Explicit, Heun
from orientflow.schemes.fsolve import ImplicitFsolve
from orientflow.schemes.implicit import CrankNicolson, Implicit
from orientflow.schemes.linearised import CrankNicolsonLinear, ImplicitLinear
from orientflow.schemes.semi_lagrangian import SemiLagrangian

SCHEMES: dict[str, type[Scheme[Any]]] = {
    cls.name: cls for cls in (Explicit, Heun, Implicit, CrankNicolson, ImplicitFsolve,
                              ImplicitLinear, CrankNicolsonLinear, SemiLagrangian)
}


def make_scheme(scheme: str | Scheme[Any], **settings: Any) -> Scheme[Any]:
    """A scheme instance from its name (see ``SCHEMES``) and settings, or the instance itself."""
    if isinstance(scheme, Scheme):
        return scheme
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r}; choose one of {sorted(SCHEMES)}")
    return SCHEMES[scheme](**settings)
