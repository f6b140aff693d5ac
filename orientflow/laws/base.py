"""The contract every parameter law follows.

A law maps the grain's shape ratio ``r_g`` and the local orientation ``A`` to the model's
parameters ``(lam, psi)``.  It names its free parameters with defaults and bounds so that an
optimiser can fit any law without knowing it, and says whether it looks at ``A`` at all (a law
that does not lets the solver evaluate it once per scene instead of once per node and step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from orientflow.errors import ConfigError


@dataclass(frozen=True)
class Parameter:
    """One free parameter of a law: its default value and closed bounds."""

    default: float
    lower: float = -np.inf
    upper: float = np.inf


class Law:
    """Base class of a parameter law.

    Subclasses declare ``parameters`` (name -> :class:`Parameter`), set ``depends_on_A`` and
    implement :meth:`evaluate`.  The constructor takes the parameters as keyword arguments,
    so ``MyLaw(alpha=0.3)`` and a Hydra config ``{_target_: ..., alpha: 0.3}`` both work.
    """

    parameters: ClassVar[dict[str, Parameter]] = {}
    depends_on_A: ClassVar[bool] = False

    def __init__(self, **values: float) -> None:
        unknown = set(values) - set(self.parameters)
        if unknown:
            raise ConfigError(
                f"law {type(self).__name__} has no parameter(s) {sorted(unknown)}; "
                f"its parameters are {list(self.parameters)}"
            )
        self.values: dict[str, float] = {}
        for name, spec in self.parameters.items():
            value = float(values.get(name, spec.default))
            if not np.isfinite(value) or not spec.lower <= value <= spec.upper:
                raise ConfigError(
                    f"law {type(self).__name__}: parameter {name}={value} is outside its "
                    f"bounds [{spec.lower}, {spec.upper}]"
                )
            self.values[name] = value

    @property
    def name(self) -> str:
        return type(self).__name__

    def __getattr__(self, item: str) -> float:
        values = self.__dict__.get("values", {})
        if item in values:
            return values[item]
        raise AttributeError(item)

    def vector(self) -> np.ndarray:
        """The parameter values in declaration order, shape ``(n_parameters,)``."""
        return np.array([self.values[name] for name in self.parameters])

    def with_vector(self, vector: np.ndarray) -> Law:
        """A law of the same class with the parameters of ``vector`` (declaration order)."""
        return type(self)(**dict(zip(self.parameters, map(float, vector), strict=True)))

    @classmethod
    def bounds(cls) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds in declaration order, each shape ``(n_parameters,)``."""
        specs = cls.parameters.values()
        return np.array([s.lower for s in specs]), np.array([s.upper for s in specs])

    def evaluate(self, r_g: float, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lam, psi)`` for shape ratio ``r_g`` and tensors ``A`` of shape ``(..., 3, 3)``.

        Both outputs broadcast over A's leading axes; an A-independent law may return scalars.
        """
        raise NotImplementedError

    def __call__(self, r_g: float, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.evaluate(r_g, A)

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v:.6g}" for k, v in self.values.items())
        return f"{self.name}({inner})"
