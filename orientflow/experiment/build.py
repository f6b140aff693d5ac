"""Building a run's objects from its config: the law, scheme, gradient estimator and
optimizer of their ``_target_`` (each resolved and type-checked before it is called), the
solve and fit options, the scenes, and their inlets.

Every function raises :class:`~orientflow.errors.ConfigError` with one sentence naming the
key for what a user can fix.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from orientflow.errors import ConfigError
from orientflow.experiment import config as schema
from orientflow.fitting.inlet import prepare_inlets
from orientflow.gradients import GradientEstimator
from orientflow.laws.base import Law
from orientflow.optimizers.base import Optimizer
from orientflow.scenes.io import load_scene_isolated
from orientflow.scenes.scene import Scene, SceneError
from orientflow.schemes.base import Scheme


def _locate(target: Any, key: str) -> Any:
    """The object a ``_target_`` string names, imported but not called."""
    if not isinstance(target, str) or not target.strip():
        raise ConfigError(f"{key} must be the import path of a class, got {target!r}")
    try:
        return hydra.utils.get_object(target)
    except Exception as error:  # an unknown module or name: the user's typo
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ConfigError(f"{key} {target!r} cannot be imported ({reason})") from None


def _returns(function: Any, cls: type) -> bool:
    """Whether ``function`` declares (by annotation) that it returns a ``cls``."""
    try:
        returned = inspect.signature(function, eval_str=True).return_annotation
    except (TypeError, ValueError, NameError):
        return False
    return isinstance(returned, type) and issubclass(returned, cls)


def _call_target(node: DictConfig, group: str, base: type, example: str, *,
                 numbers_only: bool = False, factory: bool = False) -> Any:
    """Build ``cfg.<group>`` from its ``_target_`` after checking what will be called.

    The target is imported, then refused unless it is a subclass of ``base`` (or, with
    ``factory``, a function annotated to return one); the other keys must bind to its
    signature (and be numbers with ``numbers_only``).  Only then is it called, with plain
    values: nested ``_target_`` nodes are never instantiated.

    Raises:
        ConfigError: no or a wrong ``_target_``, Hydra's ``_args_``/``_partial_`` keys,
            unknown parameters, a value of the wrong kind; the message names the key.
    """
    if not isinstance(node, DictConfig) or "_target_" not in node:
        raise ConfigError(f"{group} has no _target_ (its class, e.g. {example})")
    target = node.get("_target_")
    special = sorted(str(k) for k in node if str(k).startswith("_") and k != "_target_")
    if special:
        raise ConfigError(f"{group}: {', '.join(special)} are not supported; give the "
                          "target's parameters as plain keys")
    built_by = _locate(target, f"{group}._target_")
    kind = f"{base.__module__}.{base.__name__}"
    if isinstance(built_by, type):
        if not issubclass(built_by, base):
            raise ConfigError(f"{group}._target_ {target} is not a subclass of {kind}")
    elif not (factory and callable(built_by) and _returns(built_by, base)):
        raise ConfigError(f"{group}._target_ {target} is not a subclass of {kind}"
                          + (f" nor a function annotated to return a {base.__name__}"
                             if factory else ""))
    container = OmegaConf.to_container(node, resolve=True)
    assert isinstance(container, dict)  # node is a DictConfig
    parameters = {str(k): v for k, v in container.items() if k != "_target_"}
    if numbers_only:
        # A law's free parameters are numbers; its other options (e.g. Spline's shape) may
        # be words, which the law's constructor checks.
        declared = getattr(built_by, "parameters", None)
        for key, value in parameters.items():
            if isinstance(declared, dict) and key not in declared and isinstance(value, str):
                continue
            _check_number(value, f"{group}.{key}")
    try:
        inspect.signature(built_by).bind(**parameters)
    except TypeError as error:
        raise ConfigError(f"{group} {target}: {error}") from None
    except ValueError:  # no signature to inspect (a C type); the call itself will tell
        pass
    accepted = _keywords(built_by) if isinstance(built_by, type) else None
    unknown = sorted(set(parameters) - accepted) if accepted is not None else []
    if unknown and accepted is not None:
        raise ConfigError(f"{group} {target}: unknown parameter(s) {unknown}; it takes "
                          f"{', '.join(sorted(accepted))}")
    built = built_by(**parameters)
    if not isinstance(built, base):  # a factory that lied about its return type
        raise ConfigError(f"{group}._target_ {target} returned a {type(built).__name__}, "
                          f"not a {kind}")
    return built


def _keywords(cls: type) -> set[str] | None:
    """The keyword arguments ``cls(...)`` accepts, following ``**options`` passed up the
    class hierarchy; None when some ``__init__`` accepts any keyword."""
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        if klass is object:
            return None
        try:
            parameters = inspect.signature(init).parameters.values()
        except (TypeError, ValueError):
            return None
        names |= {p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD,
                                                           p.KEYWORD_ONLY)} - {"self"}
        if not any(p.kind == p.VAR_KEYWORD for p in parameters):
            return names
    return None


def _check_number(value: Any, key: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} must be a number, got {value!r}")


def _build(group_cfg: DictConfig, group: str, base: type, example: str) -> Any:
    """Build ``cfg.<group>`` (law or scheme) after checking that its parameters are numbers."""
    return _call_target(group_cfg, group, base, example, numbers_only=True)


def build_law(law_cfg: DictConfig) -> Law:
    """The law of ``cfg.law``: ``_target_`` is its class, the other keys its parameters.

    Raises:
        ConfigError: a parameter is not a number, is unknown or is outside its bounds, or
            the target is not a :class:`~orientflow.laws.Law`.
    """
    law: Law = _build(law_cfg, "law", Law, "orientflow.laws.Nadler")
    return law


def build_scheme(scheme_cfg: DictConfig) -> Scheme:
    """The marching scheme of ``cfg.scheme`` (an :class:`~orientflow.schemes.Scheme`)."""
    scheme: Scheme = _build(scheme_cfg, "scheme", Scheme, "orientflow.schemes.implicit.Implicit")
    return scheme


def build_gradient(gradient_cfg: DictConfig) -> GradientEstimator:
    """The velocity-gradient estimator of ``cfg.gradient`` (an
    :class:`~orientflow.gradients.GradientEstimator`); its switches (``divergence_free``,
    ``twicing``) must be booleans, its other parameters numbers."""
    if isinstance(gradient_cfg, DictConfig):
        for item, value in gradient_cfg.items():
            key = str(item)
            if key in ("divergence_free", "twicing"):
                if not isinstance(value, bool):
                    raise ConfigError(f"gradient.{key} must be true or false, got {value!r}")
            elif not key.startswith("_"):
                _check_number(value, f"gradient.{key}")
    estimator: GradientEstimator = _call_target(gradient_cfg, "gradient", GradientEstimator,
                                                "orientflow.gradients.Auto")
    return estimator


def build_optimizer(optimizer_cfg: DictConfig) -> Optimizer:
    """The optimizer of ``cfg.optimizer`` (an :class:`~orientflow.optimizers.Optimizer`)."""
    optimizer: Optimizer = _call_target(optimizer_cfg, "optimizer", Optimizer,
                                        "orientflow.optimizers.CMA")
    return optimizer


def solve_options(cfg: DictConfig, scheme: Scheme) -> dict[str, Any]:
    """Keyword arguments of :func:`orientflow.solve`: ``cfg.solve`` (checked by
    :class:`orientflow.experiment.config.SolveConfig`) plus the scheme and the gradient estimator
    (``cfg.gradient``)."""
    checked = schema.validate(cfg)["solve"]
    options = {"scheme": scheme, **dataclasses.asdict(checked)}
    if cfg.get("gradient") is not None:
        options["gradient"] = build_gradient(cfg.gradient)
    return options


def load_scenes(scene_cfg: DictConfig) -> list[Scene]:
    """The run's scenes: ``generator`` (a ``_target_`` returning a Scene) or ``names``
    (packaged scene names or file paths, read with :func:`orientflow.load_scene`).

    Raises:
        ConfigError: neither is given, or a name is unknown or a file unreadable.
    """
    if "generator" in scene_cfg and scene_cfg.generator is not None:
        return [_call_target(scene_cfg.generator, "scene.generator", Scene,
                             "orientflow.kinematic_hopper", factory=True)]
    if OmegaConf.is_missing(scene_cfg, "names"):
        raise ConfigError("scene.names is not set: give packaged names or file paths, e.g. "
                          "scene.names=[rice_10mm] or scene=file scene.names=[/data/run.h5]")
    names = scene_cfg.names
    if isinstance(names, str):
        names = [names]
    if len(names) == 0:
        raise ConfigError("scene.names is empty: give at least one scene")
    scenes = []
    for name in names:
        try:
            # Files from elsewhere are read in a child process: a hostile one cannot hang
            # or crash the run.
            scenes.append(load_scene_isolated(str(name)))
        except SceneError as error:
            raise ConfigError(f"scene {str(name)!r} cannot be loaded: {error}") from None
    seen = [s.name for s in scenes]
    if len(set(seen)) != len(seen):
        raise ConfigError(f"scene.names loads the same scene twice ({seen}); give each once")
    return scenes


def fit_options(cfg: DictConfig) -> dict[str, Any]:
    """Keyword arguments of :func:`orientflow.fitting.driver.fit`: ``cfg.fit`` (checked by
    :class:`orientflow.experiment.config.FitConfig`) and ``cfg.score.representation``."""
    options = dataclasses.asdict(schema.validate(cfg)["fit"])
    options.setdefault("representation", str(cfg.get("score", {}).get("representation", "T")))
    return options


def prepare_from_config(cfg: DictConfig, scenes: list[Scene], law: Law,
                        solve_options: dict[str, Any]) -> list[Scene]:
    """:func:`orientflow.fitting.inlet.prepare_inlets` with the run's ``cfg.inlet``
    (``fraction``, ``objective``) and ``cfg.score.representation``; a config without an
    ``inlet`` node keeps the scenes'.

    Raises:
        ValueError: a bad ``inlet.fraction`` or ``inlet.objective``, naming the key.
    """
    inlet_cfg = cfg.get("inlet") if hasattr(cfg, "get") else None
    if not inlet_cfg:
        return list(scenes)
    fraction = inlet_cfg.get("fraction", "fit")
    if isinstance(fraction, str) and fraction not in ("fit", "keep"):
        raise ValueError(f"inlet.fraction must be 'fit', 'keep' or a number in [0, 1], got "
                         f"{fraction!r}")
    if not isinstance(fraction, str) and (isinstance(fraction, bool)
                                          or not 0.0 <= float(fraction) <= 1.0):
        raise ValueError(f"inlet.fraction must be 'fit', 'keep' or a number in [0, 1], got "
                         f"{fraction!r}")
    objective = str(inlet_cfg.get("objective", "e_a"))
    if objective not in ("e_a", "err"):
        raise ValueError(f"inlet.objective must be 'e_a' or 'err', got {objective!r}")
    score_cfg = cfg.get("score") or {}
    return prepare_inlets(scenes, law, solve_options, fraction, objective=objective,
                          representation=str(score_cfg.get("representation", "T")))
