"""The shipped schemes by name, and a scheme from its name.

``SCHEMES`` maps each name to its class and imports a scheme's module when the scheme is
first asked for: a run marches with one scheme, and importing all five scheme modules with
the package cost 5-6 ms of CPU for the four a default run never uses (importing them
after the app, 5 fresh processes, one core).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Any

from orientflow.errors import ConfigError
from orientflow.schemes.base import Scheme

# name -> (module under orientflow.schemes, class); each class's ``name`` is its key here
# (tests/test_lazy_imports.py checks it).
_WHERE = {"explicit": ("explicit", "Explicit"), "heun": ("explicit", "Heun"),
          "implicit": ("implicit", "Implicit"),
          "crank_nicolson": ("implicit", "CrankNicolson"),
          "implicit_fsolve": ("fsolve", "ImplicitFsolve"),
          "implicit_linear": ("linearised", "ImplicitLinear"),
          "crank_nicolson_linear": ("linearised", "CrankNicolsonLinear"),
          "semi_lagrangian": ("semi_lagrangian", "SemiLagrangian")}


class _Schemes(Mapping[str, "type[Scheme[Any]]"]):
    """The read-only table ``{name: scheme class}``; a class's module is imported on its
    first lookup."""

    def __getitem__(self, name: str) -> type[Scheme[Any]]:
        module, cls = _WHERE[name]
        found: type[Scheme[Any]] = getattr(
            importlib.import_module(f"orientflow.schemes.{module}"), cls)
        return found

    def __iter__(self) -> Iterator[str]:
        return iter(_WHERE)

    def __len__(self) -> int:
        return len(_WHERE)

    def __repr__(self) -> str:
        return f"SCHEMES({', '.join(_WHERE)})"


SCHEMES: Mapping[str, type[Scheme[Any]]] = _Schemes()


def make_scheme(scheme: str | Scheme[Any], **settings: Any) -> Scheme[Any]:
    """A scheme instance from its name (see ``SCHEMES``) and settings, or the instance itself."""
    if isinstance(scheme, Scheme):
        return scheme
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r}; choose one of {sorted(SCHEMES)}")
    return SCHEMES[scheme](**settings)
