"""Building a run's objects from its config: the law, scheme, gradient estimator and
optimizer of their ``_target_`` (each resolved and type-checked before it is called), the
solve and fit options, the scenes, and their inlets.

Every function raises :class:`~orientflow.errors.ConfigError` with one sentence naming the
key for what a user can fix.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
from typing import TYPE_CHECKING, Any

import hydra
from omegaconf import DictConfig, OmegaConf

from orientflow.errors import ConfigError
from orientflow.experiment import config as schema
from orientflow.fitting.inlet import prepare_inlets
from orientflow.gradients import DEFAULT_GRADIENT, GradientEstimator
from orientflow.laws.base import Law
from orientflow.lifetime import law_time_limit_s
from orientflow.scenes.importers import OPTIONAL_VARIABLES, VARIABLES
from orientflow.scenes.io import MAX_NODES, load_scene_isolated
from orientflow.scenes.scene import Scene, SceneError
from orientflow.schemes.base import Scheme
from orientflow.schemes.options import NAMES as SOLVE_OPTION_NAMES
from orientflow.schemes.options import SolveOptions

if TYPE_CHECKING:
    from orientflow.optimizers.base import Optimizer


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
        if inspect.isabstract(built_by):
            missing = ", ".join(sorted(getattr(built_by, "__abstractmethods__", ())))
            raise ConfigError(f"{group}._target_ {target} is abstract (it leaves {missing} "
                              f"to its subclasses); choose a concrete one, e.g. {example}")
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
    try:
        built = built_by(**parameters)
    except ConfigError:
        raise
    except (ValueError, TypeError, OverflowError, MemoryError) as error:
        # The constructor refused one of the values it was given (they were bound to its
        # signature above): the user's input, told in one line with the constructor's reason.
        raise ConfigError(f"{group} {target}: {error}") from None
    except Exception as error:
        if getattr(built_by, "__module__", "").startswith("orientflow."):
            raise  # orientflow's own constructor: a bug, shown with its traceback
        raise ConfigError(f"{group} {target} (a plugin) failed to build: "
                          f"{type(error).__name__}: {error}") from error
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


def _from_start_directory(name: str) -> str:
    """A relative scene path from the directory the command started in: with
    ``hydra.job.chdir=true`` the run moved into its own directory first, and a file that
    exists was "does not exist".  A packaged name or an absolute path is returned as is."""
    if os.path.isabs(name):
        return name
    # Hydra is loaded wherever a run has a HydraConfig; without one (compose API) there
    # was no change of directory.
    from hydra.core.hydra_config import HydraConfig

    try:
        start = str(HydraConfig.get().runtime.cwd)
    except ValueError:
        return name
    candidate = os.path.join(start, name)
    return candidate if start != os.getcwd() and os.path.exists(candidate) else name


def build_law(law_cfg: DictConfig) -> Law:
    """The law of ``cfg.law``: ``_target_`` is its class, the other keys its parameters.

    Raises:
        ConfigError: a parameter is not a number, is unknown or is outside its bounds, or
            the target is not a :class:`~orientflow.laws.Law`.
    """
    law: Law = _build(law_cfg, "law", Law, "orientflow.laws.Nadler")
    if law._plugin:  # its calls have a time limit: a bad ORIENTFLOW_LAW_TIME_LIMIT_S fails now
        law_time_limit_s()
    return law


def build_scheme(scheme_cfg: DictConfig) -> Scheme:
    """The marching scheme of ``cfg.scheme`` (an :class:`~orientflow.schemes.Scheme`)."""
    scheme: Scheme = _build(scheme_cfg, "scheme", Scheme, "orientflow.schemes.implicit.Implicit")
    return scheme


# Widths of the velocity smoothing, in grid nodes: wider smooths away every scene there is
# (the packaged grids are 39-78 nodes across) and a Gaussian's kernel grows with it, so
# gradient.sigma_nodes=1e6 would allocate and convolve for hours.
MAX_SMOOTHING_NODES = {"sigma_nodes": 100.0, "window": 201.0}
# Optimizer seeds: numpy's and nevergrad's generators take 0 .. 2**32 - 1.
MAX_SEED = 2**32 - 1


def build_gradient(gradient_cfg: DictConfig) -> GradientEstimator:
    """The velocity-gradient estimator of ``cfg.gradient`` (an
    :class:`~orientflow.gradients.GradientEstimator`); its switches (the estimator's fields
    whose default is a bool, e.g. ``divergence_free``, ``twicing``) must be booleans, its
    other parameters numbers, its smoothing widths at most :data:`MAX_SMOOTHING_NODES`."""
    if isinstance(gradient_cfg, DictConfig):
        target = gradient_cfg.get("_target_")
        estimator_class = _locate(target, "gradient._target_") if target else None
        fields = (dataclasses.fields(estimator_class)
                  if dataclasses.is_dataclass(estimator_class) else ())
        switches = {f.name for f in fields if isinstance(f.default, bool)}
        # A target that is no estimator is refused by its type (_call_target), not by the
        # values of the keys it cannot take.
        checked = target is None or (isinstance(estimator_class, type)
                                     and issubclass(estimator_class, GradientEstimator))
        for item, value in gradient_cfg.items() if checked else ():
            key = str(item)
            if fields and key not in {f.name for f in fields}:
                continue  # not a parameter of the estimator: _call_target names the keys
            if key in switches:
                if not isinstance(value, bool):
                    raise ConfigError(f"gradient.{key} must be true or false, got {value!r}")
            elif not key.startswith("_"):
                _check_number(value, f"gradient.{key}")
                if key in MAX_SMOOTHING_NODES and value > MAX_SMOOTHING_NODES[key]:
                    raise ConfigError(f"gradient.{key} must be at most "
                                      f"{MAX_SMOOTHING_NODES[key]:g} grid nodes, got {value!r}")
    estimator: GradientEstimator = _call_target(gradient_cfg, "gradient", GradientEstimator,
                                                "orientflow.gradients.Auto")
    return estimator


def build_optimizer(optimizer_cfg: DictConfig) -> Optimizer:
    """The optimizer of ``cfg.optimizer`` (an :class:`~orientflow.optimizers.Optimizer`);
    its ``seed`` must be an integer in [0, 2**32 - 1]."""
    seed = optimizer_cfg.get("seed") if isinstance(optimizer_cfg, DictConfig) else None
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                             or not 0 <= seed <= MAX_SEED):
        raise ConfigError(f"optimizer.seed must be an integer in [0, {MAX_SEED}], got {seed!r}")
    # Imported on use: the optimizers package (three optimizers, their dataclasses) costs
    # about 4 ms of CPU that a run without a fit does not need.
    from orientflow.optimizers.base import Optimizer

    optimizer: Optimizer = _call_target(optimizer_cfg, "optimizer", Optimizer,
                                        "orientflow.optimizers.CMA")
    return optimizer


def solve_options(cfg: DictConfig, scheme: Scheme, solve: SolveOptions | None = None
                  ) -> dict[str, Any]:
    """Keyword arguments of :func:`orientflow.solve`: the scheme and the fields of the
    checked ``solve`` section, the gradient estimator from the ``gradient`` group
    (``cfg.gradient``).

    ``solve``: the section as the app checked it (``RunConfig.solve``, validated once per
    run; a workflow passes ``context.config.solve``); None checks ``cfg.solve`` here (a
    script without a :class:`~orientflow.experiment.config.RunConfig`).
    """
    checked = schema.validate(cfg).solve if solve is None else solve
    if cfg.get("gradient") is not None:
        if checked.gradient != DEFAULT_GRADIENT:
            raise ConfigError("solve.gradient is set by the gradient group: use "
                              f"gradient={checked.gradient} instead of solve.gradient")
        checked = dataclasses.replace(checked, gradient=build_gradient(cfg.gradient))
    options = {name: getattr(checked, name) for name in SOLVE_OPTION_NAMES}
    if options["compiled"] is None:  # unset: a fit (which asks for the kernels) decides
        del options["compiled"]
    return {"scheme": scheme, **options}


def load_scenes(scene_cfg: DictConfig) -> list[Scene]:
    """The run's scenes: ``generator`` (a ``_target_`` returning a Scene) or ``names``
    (packaged scene names or file paths, read with :func:`orientflow.load_scene`).

    Raises:
        ConfigError: neither is given, or a name is unknown or a file unreadable.
    """
    if not isinstance(scene_cfg, DictConfig):
        raise ConfigError("scene is not set: choose one, e.g. scene=rice_10mm, or scene=file "
                          "scene.names=[/data/run.h5]")
    if "generator" in scene_cfg and scene_cfg.generator is not None:
        _check_generator(scene_cfg.generator)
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
    mapping = _scene_mapping(scene_cfg)
    scenes = []
    for name in names:
        # A mapping renames the variables of .mat and .npz files only.
        options: dict[str, Any] = ({"mapping": mapping} if mapping and _imports(str(name))
                                   else {})
        try:
            # Files from elsewhere are read in a child process: a hostile one cannot hang
            # or crash the run.
            scenes.append(load_scene_isolated(_from_start_directory(str(name)), **options))
        except SceneError as error:
            message = str(error)
            if error.field in IMPORTED_VARIABLES and "; map names with" in message:
                # The importer's hint is the library's (mapping={...}); the app's is a key.
                message = (message.split("; map names with", 1)[0]
                           + f"; map names with scene.mapping.{error.field}=<variable name>")
            raise ConfigError(f"scene {str(name)!r} cannot be loaded: {message}") from None
    seen = [s.name for s in scenes]
    if len(set(seen)) != len(seen):
        raise ConfigError(f"scene.names loads the same scene twice ({seen}); give each once")
    return scenes


def _imports(name: str) -> bool:
    return name.lower().endswith((".mat", ".npz"))


def _scene_mapping(scene_cfg: DictConfig) -> dict[str, str]:
    """``scene.mapping``: orientflow variable name -> the name in a .mat/.npz file (null:
    the same name).

    Raises:
        ConfigError: an unknown orientflow name or a name that is not text.
    """
    node = scene_cfg.get("mapping")
    if node is None:
        return {}
    if not isinstance(node, DictConfig):
        raise ConfigError(f"scene.mapping must map orientflow names to the file's variable "
                          f"names, e.g. scene.mapping.u=vel_x, got {node!r}")
    mapping = {}
    for item, value in node.items():
        key = str(item)
        if key not in IMPORTED_VARIABLES:
            raise ConfigError(f"scene.mapping.{key} is not an orientflow variable; the "
                              f"names are {', '.join(IMPORTED_VARIABLES)}")
        if value is None:
            continue
        if not isinstance(value, str) or not value:
            raise ConfigError(f"scene.mapping.{key} must be the file's variable name, got "
                              f"{value!r}")
        mapping[key] = value
    return mapping


IMPORTED_VARIABLES = VARIABLES + OPTIONAL_VARIABLES


# Lengths (mm) and speeds (mm/s) of the analytic generators, which must be positive.
POSITIVE_GENERATOR_KEYS = ("width", "outlet_width", "B", "spacing", "height_above_outlet",
                           "height_above_orifice", "radius", "orifice_radius", "outlet_radius",
                           "mean_velocity", "half_angle_deg")


def _check_generator(generator_cfg: DictConfig) -> None:
    """Refuse a generator's values before anything is allocated: a value where the generator
    takes a number (its default is one) must be a finite number, a length or speed positive
    (:data:`POSITIVE_GENERATOR_KEYS`), and the grid (``nx``, ``ny``) integers >= 3 with at
    most ``MAX_NODES`` nodes, the limit of the scene files orientflow reads."""
    if not isinstance(generator_cfg, DictConfig):
        return
    generator = _locate(generator_cfg.get("_target_"), "scene.generator._target_")
    if not _returns(generator, Scene):  # refused by _call_target, with the reason
        return
    try:
        defaults = {name: parameter.default for name, parameter
                    in inspect.signature(generator).parameters.items()}
    except (TypeError, ValueError):
        defaults = {}
    for item, value in generator_cfg.items():
        key = str(item)
        default = defaults.get(key)
        numeric = isinstance(default, (int, float)) and not isinstance(default, bool)
        if key.startswith("_") or not (numeric or key in POSITIVE_GENERATOR_KEYS):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (
                not math.isfinite(value)):
            raise ConfigError(f"scene.generator.{key} must be a finite number, got {value!r}")
        if key in POSITIVE_GENERATOR_KEYS and not value > 0:
            raise ConfigError(f"scene.generator.{key} must be > 0, got {value!r}")
    sizes = {key: generator_cfg.get(key, defaults.get(key)) for key in ("nx", "ny")}
    for key, value in sizes.items():
        if value is not None and not (isinstance(value, int) and value >= 3):
            raise ConfigError(f"scene.generator.{key} must be an integer >= 3 (grid nodes), "
                              f"got {value!r}")
    if None not in sizes.values() and sizes["nx"] * sizes["ny"] > MAX_NODES:
        raise ConfigError(f"scene.generator's grid of {sizes['nx']} x {sizes['ny']} nodes is "
                          f"more than the {MAX_NODES} orientflow handles")


def check_config(cfg: DictConfig, checked: schema.RunConfig | None = None) -> None:
    """Build what a run builds from its config before the run starts: the law, the scheme,
    the solve options (gradient estimator included), the optimizer when one is chosen, and
    the scene node's shape (a generator's target and grid; names are loaded by the run).
    ``checked``: the config's sections as the app validated them (None: validated here).

    Raises:
        ConfigError: the first problem, naming the key.
    """
    for group in ("scene", "law", "scheme"):
        if not isinstance(cfg.get(group), DictConfig):
            raise ConfigError(f"{group} is not set (was it removed with ~{group}?); choose "
                              f"one, e.g. {group}={_EXAMPLE_CHOICES[group]}")
    scene_cfg = cfg.scene
    if scene_cfg.get("generator") is not None:
        _check_generator(scene_cfg.generator)
    build_law(cfg.law)
    solve_options(cfg, build_scheme(cfg.scheme), None if checked is None else checked.solve)
    optimizer_cfg = cfg.get("optimizer")
    if isinstance(optimizer_cfg, DictConfig) and optimizer_cfg.get("_target_"):
        build_optimizer(optimizer_cfg)


_EXAMPLE_CHOICES = {"scene": "rice_10mm", "law": "nadler", "scheme": "semi_lagrangian"}


def fit_options(config: schema.RunConfig) -> dict[str, Any]:
    """Keyword arguments of :func:`orientflow.fitting.driver.fit`: the run's ``fit`` section
    and its ``score.representation``."""
    return {**dataclasses.asdict(config.fit), "representation": config.score.representation}


def prepare_from_config(config: schema.RunConfig, scenes: list[Scene], law: Law,
                        solve_options: list[dict[str, Any]]) -> list[Scene]:
    """:func:`orientflow.fitting.inlet.prepare_inlets` with the run's ``inlet`` section
    (``fraction``, ``objective``; checked by
    :class:`~orientflow.experiment.config.InletConfig`) and ``score.representation``, each
    scene with its own solve options (``solve_options``, one per scene: with its kinematics,
    :func:`orientflow.experiment.run.with_kinematics`)."""
    return [prepare_inlets([scene], law, options, config.inlet.fraction,
                           objective=config.inlet.objective,
                           representation=config.score.representation)[0]
            for scene, options in zip(scenes, solve_options, strict=True)]
