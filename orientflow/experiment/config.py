"""The typed config: schemas of the app's ``solve``, ``inlet``, ``score``, ``fit``, ``output``
and ``checks`` sections, the config groups and the output levels.

The dataclasses below are registered in Hydra's ConfigStore as ``orientflow_schema`` and
sit first in ``conf/config.yaml``'s defaults list, so everything merged on top of them (the
YAML files, experiment presets and command-line overrides) is type-checked while Hydra
composes the config: ``solve.v_min=abc`` or ``solve.substepz=2`` fails before anything runs.
:func:`validate` then checks what types cannot express (ranges, choices) and refuses keys a
``+`` override smuggled in; its messages list the valid keys.

**Adding a key** to one of these sections is a one-line change: add a field with its type
and default to the dataclass (and, if it has a range or a set of choices, one check in that
dataclass's ``check``).  ``solve`` keys are passed to :func:`orientflow.solve` as keyword
arguments, ``fit`` keys to :func:`orientflow.fitting.driver.fit`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Optional

from orientflow.errors import ConfigError, check_choice, check_number
from orientflow.schemes.options import SolveOptions

# The config groups a run chooses an option of (``orientflow law=linear_zeta ...``), in the
# order of conf/config.yaml's defaults; the app records the choices, orientflow-compare
# tabulates them.
CHOICE_GROUPS = ("scene", "law", "scheme", "closure", "gradient", "optimizer", "output")
# What result.h5 holds (docs/artifacts.md): scalars only, + 2D maps, + 3D fields.
OUTPUT_LEVELS = ("scalars", "maps", "fields")

INLET_FRACTION_WORDS = ("fit", "keep")

# OmegaConf reads these annotations at run time; keep them in typing's spelling
# (``Optional[...]``), which it understands on every supported Python.
# ruff: noqa: UP007, UP045


def _number(section: str, key: str, value: Any, **rule: Any) -> None:
    """Refuse ``value`` unless it is a finite number (an integer if asked) in the range."""
    check_number(f"{section}.{key}", value, **rule)


def _choice(section: str, key: str, value: Any, choices: tuple[str, ...]) -> None:
    check_choice(f"{section}.{key}", value, choices)


@dataclass
class InletConfig:
    """``inlet.*``: the out-of-plane fraction f of the scenes' lifted inlets (docs/lifts.md).

    ``fraction`` is ``"fit"`` (estimated per scene for the run's law), ``"keep"`` (the scene
    file's own) or a number in [0, 1]; ``objective`` is what the estimate minimises;
    ``rounds`` is the thesis workflow's number of fits in a row.
    """

    # A word or a number: typed loosely (OmegaConf has no union of str and float); check()
    # validates it.
    fraction: Any = "fit"
    objective: str = "e_a"
    rounds: int = 1

    def check(self) -> None:
        """Ranges and choices of the values (types were checked by the schema)."""
        value = self.fraction
        if isinstance(value, str):
            if value not in INLET_FRACTION_WORDS:
                raise ConfigError(f"inlet.fraction must be 'fit', 'keep' or a number in "
                                  f"[0, 1], got {value!r}")
        else:
            try:
                _number("inlet", "fraction", value, low=0.0, high=1.0)
            except ConfigError:
                raise ConfigError(f"inlet.fraction must be 'fit', 'keep' or a number in "
                                  f"[0, 1], got {value!r}") from None
        _choice("inlet", "objective", self.objective, ("e_a", "err"))
        _number("inlet", "rounds", self.rounds, low=1, high=100, integer=True)


@dataclass
class ScoreConfig:
    """``score.*``: which 2D form E_A compares, the trace-1 ``"T"`` or the traceless ``"Q"``
    (docs/lifts.md)."""

    representation: str = "T"

    def check(self) -> None:
        """The choice of the value."""
        _choice("score", "representation", self.representation, ("T", "Q"))


@dataclass
class FitConfig:
    """``fit.*``: keyword arguments of :func:`orientflow.fitting.fit`.

    Add a key with one line here (type and default); ``fit`` receives it.
    """

    objective: str = "err"
    reduce: str = "mean"
    num_workers: int = 1
    free: Optional[list[str]] = None
    # {name: [lower, upper]}; typed loosely because OmegaConf cannot assign a dict to an
    # Optional[Dict] field that is None; check() validates it.
    bounds: Any = None
    constraints: str = "none"
    constraint_weight: float = 1.0
    failure_penalty: Optional[float] = None
    progress_interval_s: Optional[float] = 10.0
    # "fixed" or "profile": the inlets' out-of-plane fraction per candidate law (docs/lifts.md)
    inlet_fraction: str = "fit"
    uncertainty: bool = True

    def check(self) -> None:
        """Ranges and choices of the values (types were checked by the schema)."""
        _choice("fit", "objective", self.objective, ("err", "e_a"))
        _choice("fit", "reduce", self.reduce, ("mean", "sum"))
        _number("fit", "num_workers", self.num_workers, low=1, high=256, integer=True)
        if self.free is not None and len(self.free) == 0:
            raise ConfigError("fit.free must name at least one parameter, or be null (all)")
        if self.free is not None and len(set(self.free)) < len(self.free):
            repeated = sorted({name for name in self.free if self.free.count(name) > 1})
            raise ConfigError(f"fit.free names {', '.join(repeated)} more than once")
        if self.bounds is not None:
            if not isinstance(self.bounds, dict):
                raise ConfigError(f"fit.bounds must map parameter names to [lower, upper], "
                                  f"e.g. {{lam_a: [0, 1]}}, got {self.bounds!r}")
            for name, pair in self.bounds.items():
                if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                    raise ConfigError(f"fit.bounds.{name} must be [lower, upper], got {pair!r}")
                for value in pair:
                    _number("fit", f"bounds.{name}", value)
                if not pair[0] < pair[1]:
                    raise ConfigError(f"fit.bounds.{name} must have lower < upper, got {pair}")
        _choice("fit", "constraints", self.constraints, ("none", "penalty", "hard", "feasible"))
        _choice("fit", "inlet_fraction", self.inlet_fraction, ("fit", "fixed", "profile"))
        _number("fit", "constraint_weight", self.constraint_weight, low=0.0)
        if self.failure_penalty is not None:
            _number("fit", "failure_penalty", self.failure_penalty, low=0.0, low_open=True)
        if self.progress_interval_s is not None:
            _number("fit", "progress_interval_s", self.progress_interval_s, low=0.0,
                    low_open=True)


@dataclass
class OutputConfig:
    """``output.*``: what a run writes (the ``output`` group's YAMLs fill it in).

    Add a key with one line here (type and default).
    """

    level: str = "maps"
    plots: list[str] = dataclasses.field(default_factory=lambda: ["angles"])
    dpi: int = 120

    def check(self) -> None:
        """Ranges and choices of the values (types were checked by the schema; the figure
        names of ``plots`` are checked by the app, which draws them:
        :func:`orientflow.figures.check_plot_names`)."""
        _choice("output", "level", self.level, OUTPUT_LEVELS)
        _number("output", "dpi", self.dpi, low=10, high=1200, integer=True)


MAX_PROFILE_POINTS = 1001
MAX_BOOTSTRAP = 100_000


@dataclass
class ChecksConfig:
    """``checks.*``: the global checks after a fit (:func:`orientflow.experiment.run.run_checks`,
    docs/fitting.md)."""

    profile: list[str] = dataclasses.field(default_factory=list)
    profile_points: int = 9
    profile_width: float = 3.0
    bootstrap: int = 0
    bootstrap_standard_errors: bool = True
    seed: int = 0
    executor: str = "processes"
    num_workers: int = 1
    address: Optional[str] = None
    figures: bool = True
    budget: Optional[int] = None

    def check(self) -> None:
        """Ranges and choices of the values (types were checked by the schema)."""
        # Upper limits: each point and each replicate is a refit (seconds to minutes), so
        # more than these would not end in any sensible time (1e9 replicates ran for ever).
        _number("checks", "profile_points", self.profile_points, low=2,
                high=MAX_PROFILE_POINTS, integer=True)
        _number("checks", "profile_width", self.profile_width, low=0.0, low_open=True)
        _number("checks", "bootstrap", self.bootstrap, low=0, high=MAX_BOOTSTRAP,
                integer=True)
        # numpy's generators take seeds in [0, 2^32); the bootstrap would fail after its fit.
        _number("checks", "seed", self.seed, low=0, high=2**32 - 1, integer=True)
        _choice("checks", "executor", self.executor, ("processes", "serial", "dask"))
        _number("checks", "num_workers", self.num_workers, low=1, high=4096, integer=True)
        if self.budget is not None:
            _number("checks", "budget", self.budget, low=1, integer=True)


# The sections with a schema: name in the config -> dataclass.  ``solve`` is the numerics'
# SolveOptions itself (it validates in __post_init__).
SECTIONS: dict[str, type] = {"solve": SolveOptions, "inlet": InletConfig,
                             "score": ScoreConfig, "fit": FitConfig, "output": OutputConfig,
                             "checks": ChecksConfig}


@dataclass(frozen=True)
class RunConfig:
    """A run's checked sections, as the app hands them to a workflow
    (:attr:`orientflow.experiment.run.RunContext.config`): one typed value per key, each
    default stated once, in its section's dataclass (and ``conf/config.yaml``, which
    ``tests/test_run_config.py`` checks agrees).  Made by :func:`validate`."""

    solve: Any = dataclasses.field(default_factory=lambda: SECTIONS["solve"]())
    inlet: InletConfig = dataclasses.field(default_factory=InletConfig)
    score: ScoreConfig = dataclasses.field(default_factory=ScoreConfig)
    fit: FitConfig = dataclasses.field(default_factory=FitConfig)
    output: OutputConfig = dataclasses.field(default_factory=OutputConfig)
    checks: ChecksConfig = dataclasses.field(default_factory=ChecksConfig)


def valid_keys(section: str) -> list[str]:
    """The keys ``section`` (one of :data:`SECTIONS`) accepts."""
    return [f.name for f in dataclasses.fields(SECTIONS[section])]


def unknown_key_message(section: str, key: str) -> str:
    """One sentence refusing ``section.key``, listing the valid keys."""
    return (f"{section}.{key} is not an option; {section} takes "
            f"{', '.join(valid_keys(section))}")


def validate(cfg: Any) -> RunConfig:
    """Check the sections of :data:`SECTIONS` of a composed config.

    Args:
        cfg: the composed job config (an OmegaConf ``DictConfig`` or a plain mapping).

    Returns:
        The checked sections (a missing section has its defaults).

    Raises:
        ConfigError: an unknown key (also one added with ``+``), a value of the wrong type,
            out of range or not one of the choices; the message names the key.
    """
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        check_resolvable(cfg)
    checked: dict[str, Any] = {}
    for section, schema in SECTIONS.items():
        node = cfg.get(section) if hasattr(cfg, "get") else None
        if node is None:
            node = {}
        if isinstance(node, DictConfig):
            node = OmegaConf.to_container(node, resolve=True)
        if not isinstance(node, dict):
            raise ConfigError(f"{section} must be a mapping of options, got {node!r}")
        names = set(valid_keys(section))
        for key in node:
            if key not in names:
                raise ConfigError(unknown_key_message(section, str(key)))
        values = schema(**node)
        check = getattr(values, "check", None)
        if callable(check):  # SolveOptions checks itself (its ``check`` is an option)
            check()
        checked[section] = values
    return RunConfig(**checked)


def job_container(cfg: Any) -> dict[Any, Any]:
    """The job's config (``hydra`` left out) of a composed ``cfg``, resolved, as plain dicts
    and lists."""
    from omegaconf import OmegaConf

    return {key: OmegaConf.to_container(value, resolve=True, enum_to_str=True)
            if OmegaConf.is_config(value) else value
            for key, value in cfg.items() if key != "hydra"}


def job_yaml(container: dict[Any, Any]) -> str:
    """A :func:`job_container` as YAML, as a run records it: ``OmegaConf.to_yaml``'s form,
    without building the nodes again."""
    import yaml  # (OmegaConf's YAML library, loaded with it)
    from omegaconf._utils import get_omega_conf_dumper

    return str(yaml.dump(container, default_flow_style=False, allow_unicode=True,
                         sort_keys=False, Dumper=get_omega_conf_dumper()))


def check_resolvable(cfg: Any) -> None:
    """Resolve every interpolation of the job config (not ``hydra``), refusing one that
    cannot be: an unset environment variable (``${oc.env:UNSET}``), a missing key, a loop.

    Raises:
        ConfigError: naming the key and the reason.
    """
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    for key in cfg:
        if key == "hydra":
            continue
        try:
            node = cfg._get_node(key)
            if isinstance(node, DictConfig) or OmegaConf.is_list(node):
                OmegaConf.to_container(node, resolve=True)
            else:
                cfg[key]  # noqa: B018  (resolves the value)
        except OmegaConfBaseException as error:
            where = getattr(error, "full_key", None) or str(key)
            reason = str(error).splitlines()[0] if str(error) else type(error).__name__
            raise ConfigError(f"{where} cannot be resolved: {reason}") from None
        except RecursionError:
            raise ConfigError(f"{key} cannot be resolved: its interpolations refer to "
                              "themselves") from None


def register() -> None:
    """Store the schema in Hydra's ConfigStore as ``orientflow_schema`` (idempotent)."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    def node(schema: type) -> Any:
        # OmegaConf makes a frozen dataclass's node read-only, which would refuse the YAML
        # and the overrides merged on top of it; the instance is frozen, not the schema.
        structured = OmegaConf.structured(schema)
        OmegaConf.set_readonly(structured, False)
        return structured

    ConfigStore.instance().store(name="orientflow_schema", node={
        section: node(schema) for section, schema in SECTIONS.items()})


register()
