"""The contract every parameter law follows.

A law maps what it declares to read -- the grain's shape ratio ``r_g``, the local
orientation ``A`` or its invariants, the local kinematics (docs/model.md sections 1-2; the
full list is :data:`orientflow.laws.inputs.INPUTS`) -- to the model's parameters
``(lam, psi)``.  It names its free parameters with defaults and bounds so that an optimizer
can fit any law without knowing it.  What it declares decides how often the solver
evaluates it: a law of ``r_g`` alone once per scene, a law of the orientation or the flow
once per step and row.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from orientflow.errors import ConfigError, OrientflowError, SolverError
from orientflow.laws.inputs import (
    FLOW_INPUTS,
    ORIENTATION_INPUTS,
    FlowRow,
    LawInputs,
    check_declared,
)
from orientflow.lifetime import law_time_limit_s, time_limit


@dataclass(frozen=True)
class Parameter:
    """One free parameter of a law: its default value and closed bounds ``[lower, upper]``.

    The default is the value a run uses unless the config or an optimizer sets it; the
    bounds are the box an optimizer searches (and the constructor refuses values outside).
    """

    default: float
    lower: float = -np.inf
    upper: float = np.inf


# The samples of Law.eq320_violation, built once (a fit with the eq. 3.20 penalty checks
# every evaluation): realisable tensors covering zeta in [0, 1] (uniaxial prolate and oblate,
# planar biaxial; 21 of each) and every pair of |D'|, |W| in {0, 0.1, 1, 10, 100} 1/s.
_t = np.linspace(0.0, 1.0, 21)
_EQ320_SAMPLES = np.array([np.diag([1 / 3 + 2 * s / 3, 1 / 3 - s / 3, 1 / 3 - s / 3]) for s in _t]
                          + [np.diag([1 / 3 - s / 3, 1 / 3 + s / 6, 1 / 3 + s / 6]) for s in _t]
                          + [np.diag([0.5 + s / 2, 0.5 - s / 2, 0.0]) for s in _t])
_rates = np.array([0.0, 0.1, 1.0, 10.0, 100.0])
_strain, _spin = (a.ravel() for a in np.meshgrid(_rates, _rates))
_total = _strain + _spin
_EQ320_FLOW = FlowRow(_strain, _spin, np.where(_total > 0, (_strain - _spin) / np.where(
    _total > 0, _total, 1.0), 0.0))
del _t, _rates, _strain, _spin, _total


class Law(ABC):
    """Abstract base class of a parameter law.

    To write a law, subclass it and set or implement:

    - ``parameters``: ``{name: Parameter(default, lower, upper)}``, the free parameters in
      the order of :meth:`vector`; an empty dict for a law without any.
    - ``inputs``: the names it reads, from :data:`orientflow.laws.inputs.INPUTS`:
      ``"r_g"``; ``"A"``, ``"zeta"``, ``"ordering_2d"``, ``"eigenvalues"`` (the
      orientation); ``"strain_rate"`` (|D'|), ``"vorticity"`` (|W|), ``"flow_type"``.
    - :meth:`compute` ``(self, x)``: ``(lam, psi)`` from ``x``, a
      :class:`~orientflow.laws.inputs.LawInputs` whose attributes are the declared inputs
      (``x.zeta``, ``x.r_g``, ...), each an array over the nodes being evaluated.  Use only
      numpy operations that broadcast: the solver passes a row, a row with shifted copies,
      or several scenes at once.  Reading an undeclared input raises
      :class:`~orientflow.laws.inputs.UndeclaredInputError` naming it.

    The constructor takes the parameters as keyword arguments, so ``MyLaw(alpha=0.3)`` and
    a Hydra config ``{_target_: ..., alpha: 0.3}`` both work; read them as
    ``self.values["alpha"]`` or ``self.alpha``.
    """

    parameters: ClassVar[dict[str, Parameter]] = {}
    inputs: ClassVar[tuple[str, ...] | None] = None
    # Derived from ``inputs`` (do not set them).
    depends_on_A: ClassVar[bool] = False
    depends_on_flow: ClassVar[bool] = False
    declared_inputs: ClassVar[frozenset[str]] = frozenset({"r_g"})
    _plugin: ClassVar[bool] = False  # defined outside orientflow: its calls have a time limit

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._plugin = not cls.__module__.startswith("orientflow.")
        if cls.inputs is not None:
            if "depends_on_A" in cls.__dict__:
                raise TypeError(f"law {cls.__name__} sets both inputs and depends_on_A; "
                                "declare inputs only (depends_on_A follows from them)")
            cls.declared_inputs = check_declared(cls.__name__, cls.inputs)
            cls.depends_on_A = bool(cls.declared_inputs & ORIENTATION_INPUTS)
            cls.depends_on_flow = bool(cls.declared_inputs & FLOW_INPUTS)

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

    def penalty(self) -> float:
        """A term a fit adds to its objective at these parameters (0 here; e.g. the
        smoothness penalty of :class:`~orientflow.laws.Spline`), in the objective's units."""
        return 0.0

    @abstractmethod
    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        """``(lam, psi)`` from the declared inputs ``x``; each broadcasts over the nodes
        (shape ``x.A.shape[:-2]``, or the kinematics' shape), scalars for a law of r_g alone.

        Implement this in a law (see the class docstring)."""

    def evaluate(self, r_g: float, A: np.ndarray | None, flow: FlowRow | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``(lam, psi)`` for shape ratio ``r_g``, tensors ``A`` ``(..., 3, 3)`` (or None
        for a law that reads no orientation) and the row's kinematics ``flow``.

        Both outputs broadcast over A's leading axes; a law of r_g alone may return scalars.
        A law implements :meth:`compute`; this builds its inputs.
        """
        return self.compute(LawInputs(self.name, self.declared_inputs, r_g, A, flow))

    def __call__(self, r_g: float, A: np.ndarray | None, flow: FlowRow | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        if self._plugin:  # a law from outside orientflow may hang (orientflow.lifetime)
            with time_limit(law_time_limit_s(), f"law {self.name}"):
                try:
                    values = self._call(r_g, A, flow)
                except (OrientflowError, KeyboardInterrupt):
                    raise
                except (Exception, SystemExit) as error:  # the plugin's bug: name the law
                    raise SolverError(f"law {self.name} (a plugin) failed: "
                                      f"{type(error).__name__}: {error}") from error
            # No tensors and no kinematics: a law of r_g alone, whose values are one number.
            shape = (np.shape(A)[:-2] if A is not None else () if flow is None else None)
            return _checked_output(self.name, values, shape)
        return self._call(r_g, A, flow)

    def _call(self, r_g: float, A: np.ndarray | None, flow: FlowRow | None
              ) -> tuple[np.ndarray, np.ndarray]:
        return self.evaluate(r_g, A, flow)

    def compiled_form(self) -> tuple[str, np.ndarray] | None:
        """The law as data the compiled kernels evaluate per node, or None (the default):
        ``(kind, parameters)``, a kind name of
        :data:`orientflow.schemes.kernels.laws.KINDS` and its parameters ``(K,)``, so a
        march on the compiled path calls no Python for it between rows.  A law that
        offers one reproduces :meth:`compute` to round-off (tested); a law without one
        (every plugin law) is evaluated with numpy between the kernels' stages."""
        return None

    def _computes_as(self, owner: type[Law]) -> bool:
        """Whether this law computes as ``owner`` does: a subclass that overrides how the
        law is evaluated must not inherit ``owner``'s compiled form."""
        cls = type(self)
        return (cls.compute is owner.compute and cls.evaluate is Law.evaluate
                and cls._call is Law._call and cls.__call__ is Law.__call__)

    def eq320_violation(self, r_g_values: Sequence[float]) -> float:
        """How far the law is from thesis eq. 3.20 on the shape ratios ``r_g_values``.

        The law is evaluated on realisable tensors covering zeta in [0, 1] (uniaxial prolate
        and oblate, planar biaxial; 21 of each) and, if it reads the kinematics, on every
        pair of them with ``|D'|, |W|`` each in {0, 0.1, 1, 10, 100} 1/s; the result is the
        largest :func:`eq320_excess` (0 when the law satisfies eq. 3.20 everywhere), in units
        of lam and psi.
        """
        excesses = self.eq320_excesses(r_g_values)
        return float(excesses.sum(axis=1).max(initial=0.0))

    def eq320_excesses(self, r_g_values: Sequence[float]) -> np.ndarray:
        """Each part of eq. 3.20 separately, on the samples of :meth:`eq320_violation`:
        ``(len(r_g_values), 3, n_samples)``, how far ``lam sign(r_g)`` lies above 1, ``psi``
        below 0 and ``lam sign(r_g)`` below 0 (``|lam|`` above 1, ``psi`` below 0 and 0 for
        r_g = 0), in units of lam and psi; inf where the law gives NaN.  A least-squares fit
        takes them as residuals, one per active constraint, so that a step can slide along
        the edge of two of them (their maximum hides which one is active)."""
        samples = _EQ320_SAMPLES
        flow = _EQ320_FLOW if self.depends_on_flow else None
        # A law of the kinematics is checked on every pair of orientation and flow samples.
        shape = (len(samples),) if flow is None else (len(samples), _EQ320_FLOW.strain_rate.size)
        out = []
        for r_g in r_g_values:
            lam, psi = self(float(r_g), samples if flow is None else samples[:, None], flow)
            lam = np.broadcast_to(np.asarray(lam, dtype=float), shape)
            psi = np.broadcast_to(np.asarray(psi, dtype=float), shape)
            signed = lam * np.sign(r_g) if r_g != 0 else np.abs(lam)
            parts = np.stack([np.maximum(signed - 1.0, 0.0), np.maximum(-psi, 0.0),
                              np.maximum(-signed, 0.0) if r_g != 0 else np.zeros(shape)])
            out.append(np.nan_to_num(parts, nan=np.inf).reshape(3, -1))
        return np.array(out).reshape(len(out), 3, int(np.prod(shape)))

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v:.6g}" for k, v in self.values.items())
        return f"{self.name}({inner})"


def eq320_excess(lam: np.ndarray, psi: np.ndarray, r_g: float) -> np.ndarray:
    """Thesis eq. 3.20 elementwise: how far ``lam``, ``psi`` (arrays of one shape) of a grain
    of shape ratio ``r_g`` lie beyond ``0 < lam sign(r_g) < 1`` and ``psi > 0`` (0 where they
    satisfy it; for r_g = 0 only ``|lam| <= 1`` and ``psi >= 0``), in units of lam and psi."""
    signed = lam * np.sign(r_g) if r_g != 0 else np.abs(lam)
    excess = np.maximum(signed - 1.0, 0.0) + np.maximum(-psi, 0.0)
    if r_g != 0:
        excess = excess + np.maximum(-signed, 0.0)
    return np.asarray(excess)


def _checked_output(name: str, values: Any, shape: tuple[int, ...] | None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """A plugin law's ``(lam, psi)``: two real arrays that broadcast to the nodes' ``shape``
    (None: not known, as in a call without tensors); a wrong shape or a complex value would
    otherwise fail deep in a scheme, or be cast."""
    if not (isinstance(values, (tuple, list)) and len(values) == 2):
        raise SolverError(f"law {name} (a plugin) must return (lam, psi), got "
                          f"{type(values).__name__}")
    arrays = []
    for label, value in zip(("lam", "psi"), values, strict=True):
        if np.ma.is_masked(value):  # np.asarray would take the masked nodes' undefined data
            raise SolverError(f"law {name} (a plugin) returned {label} with masked values; "
                              "it must be numbers at every node")
        array = np.asarray(value)
        if array.dtype.kind not in "fiu":
            raise SolverError(f"law {name} (a plugin) returned {label} of dtype {array.dtype}; "
                              "it must be real numbers")
        try:
            fits = (shape is None or (array.size == 1 if shape == () else
                                      np.broadcast_shapes(array.shape, shape) == shape))
        except ValueError:
            fits = False
        if not fits:
            raise SolverError(f"law {name} (a plugin) returned {label} of shape "
                              f"{array.shape}, which does not broadcast to the nodes' {shape}")
        arrays.append(array)
    return arrays[0], arrays[1]
