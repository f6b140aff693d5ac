"""The options of a solve: one frozen, validated dataclass.

:class:`SolveOptions` is the single place a solve option is declared: its type, its one
default and its check.  :func:`orientflow.solve` takes it (``solve(scene, law, scheme,
options)``), the batch driver hands it on, the app registers it as the Hydra schema of the
config's ``solve`` section, and a fit varies it with :func:`dataclasses.replace`.  A
scheme's own settings (``tol``, ``x_order``, ...) live on the scheme instance, never here.

**Adding a solve option** is one field below (type, default, and its check in
``__post_init__`` if it has a range or choices) plus its line in ``conf/config.yaml``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Optional

from orientflow.closures import MARCH_CLOSURES
from orientflow.errors import ConfigError, check_choice, check_number
from orientflow.gradients import DEFAULT_GRADIENT, GRADIENT_ESTIMATORS, GradientEstimator
from orientflow.kinematics import Kinematics

# OmegaConf reads these annotations at run time (the class is the config's schema): keep
# them in typing's spelling, which it understands on every supported Python.
# ruff: noqa: UP007, UP045

# Each substep is a march over every row: beyond this a run takes hours, not more accuracy
# (the schemes converge at 1-16 substeps, docs/numerics.md).
MAX_SUBSTEPS = 1024
FAILURE_POLICIES = ("raise", "mask")
SPACES = ("auto", "planar", "general")


@dataclass(frozen=True)
class SolveOptions:
    """How :func:`orientflow.solve` marches, whatever the scheme.

    Attributes:
        substeps: steps per grid row (1..1024); coefficients are interpolated linearly
            between rows.
        v_min: nodes with ``v <= max(v_min * max(v), stagnant_noise * noise level)`` are
            stagnant: never divided by, held at the value of the row above, and marked
            invalid (excluded from scores).  ``v`` is the velocity the march uses (after the
            gradient estimator's smoothing).  In [0, 1).
        on_failure: ``"mask"`` (default) holds a failed node at the value above, marks it
            invalid (excluded from scores, counted in the diagnostics) and goes on;
            ``"raise"`` stops with :class:`~orientflow.errors.SolverError` naming the row
            and column.  Either way no non-finite value is returned.  One default for the
            library and the app: a run, a fit and a script all finish and report what
            failed; pass ``"raise"`` to stop at the first failure.
        exact_gradient: use the scene's exact velocity gradient (and raw ``u, v``) instead
            of estimating them.
        gradient: the velocity-gradient estimator: a name in
            :data:`orientflow.gradients.GRADIENT_ESTIMATORS`, an instance, or None (plain
            finite differences).  Its smoothed ``u, v`` are also the ones the march advects
            with and divides by.  The default ``"auto"`` smooths only noisy fields.  (In the
            app the ``gradient`` config group sets it.)
        kinematics: the :class:`~orientflow.kinematics.Kinematics` to march with, of the
            scene's grid; None (default) computes them from the scene with
            ``exact_gradient`` and ``gradient``
            (:func:`orientflow.kinematics.kinematics_of`).  A caller that solves one scene
            many times (a fit) computes them once and hands them to every solve here; a
            scene cut to its top rows gets the whole scene's, cut
            (:func:`orientflow.fitting.window.fitting_scene`).  Never set in a config.
            Left out of comparisons and the hash (arrays).
        stagnant_noise: nodes whose downward velocity is below this many times the noise
            level of ``u, v`` are stagnant (>= 0; 0 disables the rule).
        velocity_noise: the noise level of ``u, v`` (standard deviation per component,
            mm/s, >= 0); None uses the scene's estimate (``scene.velocity_noise``).
        space: ``"auto"`` (planar when possible), ``"planar"`` or ``"general"``.
        divergence_bound: a component of A beyond this magnitude (> 0) counts as divergence.
        max_courant: if set (> 0), a flowing node whose Courant number ``|u/v| h/dx`` (h the
            step, ``dy / substeps``) exceeds it is a failure under ``on_failure``.  None
            checks nothing: the damping of the psi term keeps the explicit schemes stable
            beyond their advective limit on many scenes, so the limit is the user's choice.
        check: compute the realisability check of the result (a few ms).
        compiled: march with the scheme's compiled kernels (True), its numpy ``step``
            (False), or as ``ORIENTFLOW_NUMBA`` says (None; see
            :mod:`orientflow.schemes.kernels`).  Both agree to round-off.  ``True`` means
            compiled where a kernel exists: the general space and a closure other than
            ``"quadratic"`` have none and march with numpy.
        closure: the closure of ``A4 : D`` in eq. 2.12, one of
            :data:`orientflow.closures.MARCH_CLOSURES`: ``"quadratic"`` (the thesis's, the
            default), ``"hybrid"``, ``"ibof"``, ``"orf"``.  It is part of the model: what
            each scheme guarantees with each closure is in docs/model.md section 11.  (In
            the app the ``closure`` config group sets it.)
    """

    substeps: int = 1
    v_min: float = 1.0e-3
    on_failure: str = "mask"
    exact_gradient: bool = False
    # A name, a GradientEstimator or None: typed Any for the config schema's sake.
    gradient: Any = DEFAULT_GRADIENT
    # A Kinematics or None: typed Any for the config schema's sake.
    kinematics: Any = dataclasses.field(default=None, compare=False)
    stagnant_noise: float = 1.0
    velocity_noise: Optional[float] = None
    space: str = "auto"
    divergence_bound: float = 10.0
    max_courant: Optional[float] = None
    check: bool = True
    compiled: Optional[bool] = None
    closure: str = "quadratic"

    def __post_init__(self) -> None:
        check_number("solve.substeps", self.substeps, low=1, high=MAX_SUBSTEPS, integer=True)
        object.__setattr__(self, "substeps", int(self.substeps))
        check_number("solve.v_min", self.v_min, low=0.0, high=1.0, high_open=True)
        check_choice("solve.on_failure", self.on_failure, FAILURE_POLICIES)
        check_choice("solve.exact_gradient", self.exact_gradient, (False, True))
        if not (self.gradient is None or isinstance(self.gradient, GradientEstimator)
                or (isinstance(self.gradient, str) and self.gradient in GRADIENT_ESTIMATORS)):
            raise ConfigError(f"solve.gradient must be one of {sorted(GRADIENT_ESTIMATORS)}, "
                              f"a GradientEstimator or None, got {self.gradient!r}")
        if not (self.kinematics is None or isinstance(self.kinematics, Kinematics)):
            raise ConfigError(f"solve.kinematics must be a Kinematics (computed from the "
                              f"scene, never set in a config) or None, got "
                              f"{self.kinematics!r:.80}")
        check_number("solve.stagnant_noise", self.stagnant_noise, low=0.0)
        if self.velocity_noise is not None:
            check_number("solve.velocity_noise", self.velocity_noise, low=0.0)
        check_choice("solve.space", self.space, SPACES)
        check_number("solve.divergence_bound", self.divergence_bound, low=0.0, low_open=True)
        if self.max_courant is not None:
            check_number("solve.max_courant", self.max_courant, low=0.0, low_open=True)
        check_choice("solve.check", self.check, (False, True))
        check_choice("solve.compiled", self.compiled, (None, False, True))
        check_choice("solve.closure", self.closure, MARCH_CLOSURES)

    @classmethod
    def of(cls, options: SolveOptions | None = None, **overrides: Any) -> SolveOptions:
        """``options`` (default: the defaults) with ``overrides`` replaced.

        Raises:
            ConfigError: an override that is not an option (one sentence listing them).
        """
        base = cls() if options is None else options
        if not overrides:
            return base
        unknown = sorted(set(overrides) - set(NAMES))
        if unknown:
            raise ConfigError(
                f"{unknown[0]!r} is not a solve option; SolveOptions takes "
                f"{', '.join(NAMES)} (a scheme's settings go on the scheme, e.g. "
                "CrankNicolsonLinear(x_order=4))")
        return dataclasses.replace(base, **overrides)


NAMES = tuple(field.name for field in dataclasses.fields(SolveOptions))


def solve_arguments(arguments: SolveOptions | Mapping[str, Any] | None, scheme: Any = None
                    ) -> tuple[Any, SolveOptions]:
    """``(scheme, options)`` of a solve's arguments: a :class:`SolveOptions`, or the keyword
    arguments of :func:`orientflow.solve` (``scheme`` and option fields, the form a fit and
    the app are given), or None (the defaults).  ``scheme`` is the scheme when the arguments
    name none (None: :func:`orientflow.solve`'s default).

    Raises:
        ConfigError: a keyword that is not an option.
    """
    if arguments is None:
        return scheme, SolveOptions()
    if isinstance(arguments, SolveOptions):
        return scheme, arguments
    keywords = dict(arguments)
    return keywords.pop("scheme", scheme), SolveOptions.of(None, **keywords)
