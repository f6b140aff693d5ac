"""Command-line overrides checked before Hydra composes them: keys of the typed sections,
top-level keys, and keys of the chosen option of a config group built from its ``_target_``
(Hydra alone would accept a typo under ``+`` or suggest adding the key)."""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

from orientflow.errors import ConfigError
from orientflow.experiment import config as schema


def plain_experiment(overrides: list[str] | tuple[str, ...]) -> list[str]:
    """``overrides`` with ``+experiment=NAME`` written ``experiment=NAME``: the defaults list
    names the group (``experiment: null``), so Hydra would refuse to add it a second time;
    the ``+`` spelling of earlier versions keeps working."""
    return [o[1:] if o.startswith("+experiment=") else o for o in overrides]


def check_override_keys(overrides: list[str] | tuple[str, ...]) -> None:
    """Refuse command-line overrides of ``solve``/``fit``/``output`` keys that do not exist
    (with or without ``+``), before Hydra would suggest adding them.

    Raises:
        ConfigError: naming the key and listing the section's valid keys.
    """
    basic_sweep = any(o in ("-m", "--multirun", "hydra.mode=MULTIRUN") for o in overrides) \
        and not any(o.startswith(("hydra/sweeper=", "override hydra/sweeper="))
                    for o in overrides)
    for override in overrides:
        if override.startswith("-") or ("=" not in override and not override.startswith("~")):
            continue
        if basic_sweep:
            _check_sweep(override)
        _check_hydra_job(override)
        if basic_sweep and override.partition("=")[2].lstrip().startswith("interval("):
            # Hydra's basic sweeper raises (with a traceback) on a range it cannot list.
            raise ConfigError(f"{override}: the default sweeper cannot sample an interval; "
                              "give values (0.1,0.5,1.0) or range(start,stop,step), or "
                              "choose a sweeper that samples (hydra/sweeper=...)")
        key = override.split("=", 1)[0].lstrip("~+").split("@", 1)[0]
        section, _, rest = key.partition(".")
        if not rest and section in _root_keys() - {"hydra"}:
            # (~scene, ~law, ~scheme: refused by build.check_config, with a failed record)
            if override.startswith("~") and section not in ("experiment", "scene", "law",
                                                            "scheme"):
                # Hydra would drop the section and the run go on with defaults, silently.
                raise ConfigError(f"{override} would remove {section}, which every run "
                                  f"reads; set its keys (e.g. {section}.KEY=VALUE) or choose "
                                  "another option instead")
            value = override.split("=", 1)[1].strip() if "=" in override else None
            if value in ("null", "~", "") and section in _groups():
                raise ConfigError(f"{override}: the config group {section} needs an option; "
                                  f"its options are {', '.join(_options(section))}")
        if override.startswith("+") and section.split("/", 1)[0] not in _root_keys():
            # A key nothing reads (a typo of a section or group): Hydra would add it.
            raise ConfigError(f"{section!r} is not a key of the config; its keys are "
                              f"{', '.join(sorted(_root_keys() - {'hydra'}))}")
        if section in schema.SECTIONS and rest:
            option = rest.split(".", 1)[0]
            if option not in schema.valid_keys(section):
                raise ConfigError(schema.unknown_key_message(section, option))
        if section in _BUILT_GROUPS and rest and not override.startswith(("~", "+")):
            _check_group_key(overrides, section, rest.split(".", 1)[0])


def _check_hydra_job(override: str) -> None:
    """Refuse a ``hydra.job.name`` with a path in it: it names the run's log file, and
    ``hydra.job.name=../../x`` wrote ``x.log`` two directories above the run."""
    key, _, value = override.partition("=")
    key, value = key.lstrip("+"), value.strip()
    if key == "hydra.job.name" and (re.search(r"[/\\\x00]", value) or value in (".", "..")):
        raise ConfigError(f"{override}: the job name names the run's log file; give a name "
                          "without a path (letters, digits, ._-)")


# Jobs one basic sweep may launch: range(0, 10**9) was listed for ever before its first job.
MAX_SWEEP_JOBS = 100_000


def _check_sweep(override: str) -> None:
    """Refuse a sweep the basic sweeper would end in a traceback or with no job: a range of
    step 0, a glob() matching no option (or of a key that is not a config group), more than
    :data:`MAX_SWEEP_JOBS` values, and ``hydra.launcher.n_jobs=0`` (joblib's ValueError)."""
    key, _, value = override.partition("=")
    if key.lstrip("+") == "hydra.launcher.n_jobs" and value.strip() == "0":
        raise ConfigError(f"{override}: joblib needs a number of jobs other than 0 (-1: one "
                          "per core)")
    if not value.lstrip().startswith(("range(", "glob(", "choice(")):
        return
    # Hydra's own parser (loaded by then: the app runs under Hydra).
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import Glob
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_override(override)
        pattern = parsed.value()
        if isinstance(pattern, Glob):
            group = key.lstrip("+~")
            if group not in _groups():
                raise ConfigError(f"{override}: glob() selects options of a config group, "
                                  f"and {group} is not one ({', '.join(sorted(_groups()))})")
            count = len(pattern.filter(_options(group)))
        else:
            count = sum(1 for _ in itertools.islice(parsed.sweep_iterator(),
                                                     MAX_SWEEP_JOBS + 1))
    except ConfigError:
        raise
    except (ValueError, HydraException) as error:
        raise ConfigError(f"{override}: {error}") from None
    if count == 0:
        raise ConfigError(f"{override} gives no value to sweep over")
    if count > MAX_SWEEP_JOBS:
        raise ConfigError(f"{override} gives more than {MAX_SWEEP_JOBS:,} values; sweep "
                          "fewer at a time")


def _groups() -> set[str]:
    """The package's config groups (each a directory of orientflow/conf)."""
    return {entry.name for entry in resources.files("orientflow.conf").iterdir()
            if entry.is_dir() and not entry.name.startswith(("_", "."))}


def _options(group: str) -> list[str]:
    return sorted(entry.name.removesuffix(".yaml")
                  for entry in resources.files("orientflow.conf").joinpath(group).iterdir()
                  if entry.name.endswith(".yaml"))


def _root_keys() -> set[str]:
    """The config's top-level keys: its sections, every config group of the package and
    Hydra's."""
    return {*schema.SECTIONS, *_conf_yaml("config.yaml"), *_groups()} - {"defaults"} | {"hydra"}


# Groups whose option is an object built from its _target_: a key of theirs must be one of
# the chosen option's (Hydra would answer "use +law.lam_a", which the law then refuses).
_BUILT_GROUPS = ("law", "scheme", "gradient", "optimizer")


def _group_choices(overrides: list[str] | tuple[str, ...], group: str) -> list[str]:
    """The options of ``group`` the overrides choose (several in a sweep), else the
    experiment preset's, else conf/config.yaml's default."""
    chosen: list[str] = []
    experiment = None
    for override in overrides:
        name, _, value = override.lstrip("+").partition("=")
        if name == group and value:
            chosen = [v.strip() for v in value.split(",") if v.strip()]
        elif name == "experiment" and value:
            experiment = value
    if chosen:
        return chosen
    files = [f"experiment/{experiment}.yaml"] if experiment else []
    for name in [*files, "config.yaml"]:
        defaults = _conf_yaml(name).get("defaults", []) if _conf_yaml(name) else []
        for entry in defaults:
            if isinstance(entry, dict):
                for entry_key, value in entry.items():
                    if str(entry_key).removeprefix("override ").lstrip("/") == group:
                        return [str(value)]
    return []


def _conf_yaml(name: str) -> dict[str, Any]:
    """A YAML of the package's config tree as a plain mapping ({} when it is not there)."""
    import yaml  # (OmegaConf's own YAML reader, loaded with it)

    path = resources.files("orientflow.conf").joinpath(name)
    if not path.is_file():
        return {}
    # Plain YAML, not OmegaConf nodes: only keys and defaults entries are read here, and
    # libyaml's reader (where PyYAML has it) costs a fraction of building the nodes.
    loaded = yaml.load(path.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    return {str(k): v for k, v in loaded.items()} if isinstance(loaded, dict) else {}


def _check_group_key(overrides: list[str] | tuple[str, ...], group: str, key: str) -> None:
    """Refuse ``group.key=...`` when the chosen option of ``group`` has no ``key``, saying
    which keys it has and which options have ``key``.  An option from outside the package
    (a plugin's) is left to Hydra."""
    for choice in _group_choices(overrides, group):
        options = _option_keys(group, choice)
        if not options or key in options:
            continue
        keys = [k for k in options if not str(k).startswith("_") and k not in ("name", "defaults")]
        having = sorted(Path(entry.name).stem for entry in
                        resources.files("orientflow.conf").joinpath(group).iterdir()
                        if entry.name.endswith(".yaml")
                        and key in _option_keys(group, Path(entry.name).stem))
        raise ConfigError(
            f"{group}={choice} has no key {key!r}; "
            + (f"its keys are {', '.join(map(str, keys))}" if keys else "it takes no keys")
            + (f"; {key} is a key of {', '.join(f'{group}={h}' for h in having)}"
               if having else ""))


def _option_keys(group: str, choice: str) -> dict[str, Any]:
    """The keys of option ``choice`` of ``group`` with those it takes from other options of
    the same group through its defaults list (``least_squares_global`` extends
    ``least_squares``)."""
    options = _conf_yaml(f"{group}/{choice}.yaml")
    merged: dict[str, Any] = {}
    for entry in options.get("defaults", []) or []:
        if isinstance(entry, str) and entry != "_self_" and entry != choice:
            merged.update(_option_keys(group, entry))
    return {**merged, **options}


# An override or a config line that could set Hydra's run mode (``hydra.mode``), and the
# overrides that bring configs from elsewhere (a group under hydra/, another search path).
_MODE_KEYS = ("hydra.mode", "hydra/", "hydra.searchpath")
_MODE_LINE = re.compile(r"^\s*mode\s*:", re.MULTILINE)
# Hydra's own configs (hydra-core 1.3) set no run mode; the ``mode: w`` of its debug
# logging file handler is a file mode.
_HYDRA_OWN = "pkg://hydra.conf"


def sets_no_run_mode(search_path: list[str], overrides: list[str] | tuple[str, ...]) -> bool:
    """True when neither ``overrides`` nor a YAML file of a config source on ``search_path``
    (as Hydra lists them: ``pkg://`` packages) can set ``hydra.mode``: then the run mode is
    Hydra's default, known without composing the config.  False when unsure: an override
    of a ``hydra`` key named above, a source that is not a package (``--config-dir``'s
    ``file://`` directory is not searched), a YAML line that sets a key ``mode``."""
    for override in overrides:
        key = override.lstrip("~+").split("=", 1)[0]
        if key.startswith(_MODE_KEYS):
            return False
    for source in search_path:
        if source == _HYDRA_OWN or source == "structured://":
            continue  # Hydra's own, and the schemas of the ConfigStore (no run mode)
        scheme, _, package = source.partition("://")
        if scheme != "pkg":
            return False
        try:
            if any(_MODE_LINE.search(text) for text in
                   _yaml_texts(resources.files(package.replace("/", ".")))):
                return False
        except (ImportError, OSError, UnicodeDecodeError):
            return False
    return True


def _yaml_texts(root: Any) -> Iterator[str]:
    """The text of every ``.yaml`` file in the tree of the package resource ``root``."""
    for entry in root.iterdir():
        if entry.is_dir():
            yield from _yaml_texts(entry)
        elif entry.name.endswith(".yaml"):
            yield entry.read_text()
