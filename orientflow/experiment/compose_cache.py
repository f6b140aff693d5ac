"""A disk cache of the configs Hydra composes for the ``orientflow`` command and
:func:`orientflow.app.compose_config`.

Hydra 1.3 composes a config in two parts: the defaults list and its merge (15 YAML files
parsed, the defaults tree built, a few hundred OmegaConf nodes created and merged: about
0.3 s of CPU, docs/speed.md), which depend only on the config sources and on the overrides
that choose group options; then the command line's values applied on top, and the run's
record (``hydra.overrides``, ``hydra.runtime``, ``hydra.job``).  :func:`_compose` is Hydra's
``ConfigLoaderImpl._load_configuration_impl`` step for step, with the first part unpickled
from the cache (a few ms) when its key is there; the second part runs as Hydra's own code
on every composition, so ``law.lam_a=0.5``, ``hydra.run.dir=...`` and a sweep's jobs share
an entry.

The key covers everything the first part is made of:

- the names and contents of every file of each ``pkg://`` config source (``orientflow.conf``,
  ``hydra.conf``, a plugin's);
- the whole of Hydra's ConfigStore (``structured://``: the typed schema of
  :mod:`orientflow.experiment.config`, Hydra's own configs, its plugins'), pickled;
- the overrides that choose group options (as typed), the config name, the run mode, the
  version base and the versions of Python, Hydra, OmegaConf and orientflow.

Nothing is cached where that is not enough: a search path with another kind of source
(``--config-dir``'s ``file://`` directory, which could be any tree), a ``hydra.searchpath``
override, or a primary config that extends the search path.  A cached config's resolver
cache is empty, so ``${now:...}`` is the time of the run that reads it.

The cache lives in ``$XDG_CACHE_HOME/orientflow/compose`` (``~/.cache/orientflow/compose``);
``ORIENTFLOW_COMPOSE_CACHE=0`` turns it off, another value names the directory.  Entries are
written to a temporary file and renamed, so parallel runs (a sweep's jobs, runs started
together) read whole entries or none; an entry that cannot be read, or is not this user's
own file (entries are pickles), is composed again; a cache that cannot be written costs
nothing but the time.  At most :data:`MAX_ENTRIES` are kept (the oldest are removed).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import sys
import tempfile
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

from orientflow.version import __version__

CACHE_VARIABLE = "ORIENTFLOW_COMPOSE_CACHE"
MAX_ENTRIES = 256
# A pkg:// source with more files than this is not a config tree worth hashing each run.
MAX_SOURCE_FILES = 2000


def cache_directory() -> Path | None:
    """Where composed configs are cached; None when ``ORIENTFLOW_COMPOSE_CACHE=0``, or when
    neither it nor ``XDG_CACHE_HOME`` nor the home directory gives an absolute path (a
    relative one would put the cache in the directory a run starts from)."""
    chosen = os.environ.get(CACHE_VARIABLE, "")
    if chosen.strip().lower() in ("0", "off", "false", "no"):
        return None
    if chosen:
        return Path(chosen).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg if os.path.isabs(xdg) else os.path.expanduser("~/.cache"))
    return base / "orientflow" / "compose" if base.is_absolute() else None


def _tree_digest(root: Any, digest: Any, budget: list[int]) -> bool:
    """Feed the names of every entry below ``root`` (a package resource: a directory, or a
    zip's or namespace package's) and the contents of its files into ``digest``; False when
    there are more entries than ``budget[0]``."""
    for item in sorted(root.iterdir(), key=lambda item: item.name):
        if item.name == "__pycache__":
            continue
        budget[0] -= 1
        if budget[0] < 0:
            return False
        if item.is_dir():
            digest.update(f"d {item.name}\0".encode())
            if not _tree_digest(item, digest, budget):
                return False
            digest.update(b"\0end\0")
        else:
            data = item.read_bytes()
            digest.update(f"f {item.name} {len(data)}\0".encode() + data)
    return True


def _sources_digest(search_path: list[tuple[str, str]], digest: Any) -> bool:
    """Feed every config source of ``search_path`` (``(provider, path)`` pairs) into
    ``digest``; False when one is not of a kind the cache covers."""
    for provider, path in search_path:
        scheme, _, where = path.partition("://")
        digest.update(f"source {provider} {path}\0".encode())
        if scheme == "pkg":
            try:
                root = resources.files(where.replace("/", "."))
                if not _tree_digest(root, digest, [MAX_SOURCE_FILES]):
                    return False
            except (ImportError, OSError, TypeError, ValueError):
                return False
        elif scheme == "structured":
            from hydra.core.config_store import ConfigStore

            try:
                digest.update(pickle.dumps(ConfigStore.instance().repo, protocol=4))
            except Exception:  # a node pickle cannot take: compose every time
                return False
        else:
            return False
    return True


def composition_key(sources: list[tuple[str, str]], config_name: str | None,
                    group_overrides: list[str], skip_missing: bool) -> str | None:
    """The cache key of the defaults-list composition of ``config_name`` on the config
    ``sources`` (``(provider, path)`` pairs, in Hydra's order) with the overrides that choose
    group options (``group_overrides``, as typed); None: not cached."""
    import hydra
    import omegaconf
    from hydra import version

    digest = hashlib.sha256()
    digest.update(repr((sys.version, hydra.__version__, omegaconf.__version__, __version__,
                        str(version.getbase()), config_name, group_overrides,
                        skip_missing)).encode())
    if not _sources_digest(sources, digest):
        return None
    return digest.hexdigest()


def read(directory: Path, key: str) -> tuple[Any, dict[str, Any]] | None:
    """The composition cached under ``key`` (the config before the command line's values
    are applied, and the group choices), or None (none there, or unreadable)."""
    from omegaconf import DictConfig, OmegaConf

    try:
        with open(directory / f"{key}.pickle", "rb") as handle:
            if not _own_file(os.fstat(handle.fileno())):
                return None
            entry = pickle.load(handle)
        config, choices = entry["config"], dict(entry["choices"])
    except Exception:  # missing, partial from another version, corrupt: compose again
        return None
    if not isinstance(config, DictConfig):
        return None
    OmegaConf.clear_cache(config)
    return config, choices


def _own_file(stats: os.stat_result) -> bool:
    """Whether an entry may be unpickled: a pickle runs code, so only a file of this user
    that nobody else may write (a cache directory another user can write into, say
    ``ORIENTFLOW_COMPOSE_CACHE=/tmp/shared``, is then read as empty)."""
    owner = getattr(os, "getuid", None)
    return (owner is None or stats.st_uid == owner()) and not stats.st_mode & 0o022


def snapshot(config: Any, choices: dict[str, Any]) -> bytes:
    """What :func:`write` stores: ``config`` pickled without its resolver cache (a cached
    ``${now:...}`` would date every later run), with the group choices."""
    from omegaconf import OmegaConf

    cache = OmegaConf.get_cache(config)
    OmegaConf.clear_cache(config)
    try:
        return pickle.dumps({"config": config, "choices": dict(choices)}, protocol=4)
    finally:
        OmegaConf.set_cache(config, cache)


def write(directory: Path, key: str, data: bytes) -> None:
    """Store ``data`` (:func:`snapshot`) under ``key``, atomically; failures are ignored."""
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=directory, prefix=f".{key[:16]}-",
                                             suffix=".tmp")
        try:
            with os.fdopen(handle, "wb") as out:
                out.write(data)
            os.replace(temporary, directory / f"{key}.pickle")
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
            raise
        _prune(directory)
    except Exception:  # a full disk, a read-only home: the run goes on uncached
        return


def _prune(directory: Path) -> None:
    entries = [entry for entry in os.scandir(directory) if entry.name.endswith(".pickle")]
    if len(entries) <= MAX_ENTRIES:
        return
    entries.sort(key=lambda entry: entry.stat().st_mtime)
    for entry in entries[:len(entries) - MAX_ENTRIES]:
        with contextlib.suppress(OSError):
            os.unlink(entry.path)


def _sources(repo: Any) -> list[tuple[str, str]]:
    return [(source.provider, f"{source.scheme()}://{source.path}")
            for source in repo.get_sources()]


def _compose(loader: Any, directory: Path, config_name: str | None, overrides: list[str],
             run_mode: Any, from_shell: bool = True,
             validate_sweep_overrides: bool = True) -> Any:
    """Hydra 1.3's ``ConfigLoaderImpl._load_configuration_impl``, step for step, with the
    defaults list and its composition (most of the time) read from the cache when there."""
    from hydra import __version__, version
    from hydra._internal.config_loader_impl import ConfigLoaderImpl, get_overrides_dirname
    from hydra._internal.config_repository import CachingConfigRepository
    from hydra._internal.defaults_list import Overrides, create_defaults_list
    from hydra.conf import ConfigSourceInfo
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.utils import JobRuntime
    from hydra.types import RunMode
    from omegaconf import OmegaConf, open_dict

    loader.ensure_main_config_source_available()
    parsed_overrides = OverridesParser.create().parse_overrides(overrides=overrides)
    # Hydra composes in a deep copy of the repository (CachingConfigRepository, which a
    # search path override re-initialises); a cached composition only reads the sources.
    repo = loader.repository
    skip_missing = run_mode == RunMode.MULTIRUN
    key = None
    if not any(o.get_key_element() == "hydra.searchpath" for o in parsed_overrides):
        try:
            # Which overrides choose group options (the defaults list) and which set values
            # (applied below, on every run), as Hydra's own Overrides tells them apart.
            config_overrides = Overrides(repo, parsed_overrides).config_overrides
        except Exception:  # Hydra raises it again below, as its own error
            config_overrides = None
        if config_overrides is not None:
            values = {id(o) for o in config_overrides}
            groups = [str(o.input_line) for o in parsed_overrides
                      if not o.is_sweep_override() and id(o) not in values]
            key = composition_key(_sources(repo), config_name, groups, skip_missing)
    found = read(directory, key) if key is not None else None
    if found is None:
        repo = CachingConfigRepository(loader.repository)
        loader._process_config_searchpath(config_name, parsed_overrides, repo)
    if validate_sweep_overrides:
        loader.validate_sweep_overrides_legal(overrides=parsed_overrides, run_mode=run_mode,
                                              from_shell=from_shell)
    if found is not None:
        cfg, known_choices = found
        assert config_overrides is not None  # (the key was made from them)
    else:
        defaults_list = create_defaults_list(repo=repo, config_name=config_name,
                                             overrides_list=parsed_overrides,
                                             prepend_hydra=True, skip_missing=skip_missing)
        config_overrides = defaults_list.config_overrides
        known_choices = defaults_list.overrides.known_choices
        cfg = loader._compose_config_from_defaults_list(defaults=defaults_list.defaults,
                                                        repo=repo)
        # A primary config that extends the search path (hydra.searchpath) brings sources
        # the key did not hash: not cached.
        if key is not None and _sources(repo) == _sources(loader.repository):
            write(directory, key, snapshot(cfg, known_choices))

    # From here on as Hydra: the command line's values, then the run's own record.
    OmegaConf.set_struct(cfg, True)
    OmegaConf.set_readonly(cfg.hydra, False)
    ConfigLoaderImpl._apply_overrides_to_config(config_overrides, cfg)
    app_overrides = []
    for override in parsed_overrides:
        if override.is_hydra_override():
            cfg.hydra.overrides.hydra.append(override.input_line)
        else:
            cfg.hydra.overrides.task.append(override.input_line)
            app_overrides.append(override)
    with open_dict(cfg.hydra):
        cfg.hydra.runtime.choices.update(known_choices)
        for key_name in cfg.hydra.job.env_copy:
            cfg.hydra.job.env_set[key_name] = os.environ[key_name]
    cfg.hydra.runtime.version = __version__
    cfg.hydra.runtime.version_base = version.getbase()
    cfg.hydra.runtime.cwd = os.getcwd()
    cfg.hydra.runtime.config_sources = [
        ConfigSourceInfo(path=x.path, schema=x.scheme(), provider=x.provider)
        for x in repo.get_sources()]
    if "name" not in cfg.hydra.job:
        cfg.hydra.job.name = JobRuntime().get("name")
    cfg.hydra.job.override_dirname = get_overrides_dirname(
        overrides=app_overrides, kv_sep=cfg.hydra.job.config.override_dirname.kv_sep,
        item_sep=cfg.hydra.job.config.override_dirname.item_sep,
        exclude_keys=cfg.hydra.job.config.override_dirname.exclude_keys)
    cfg.hydra.job.config_name = config_name
    return cfg


@contextlib.contextmanager
def cached_composition() -> Iterator[None]:
    """Within: Hydra's compositions (a run's, a sweep's and each of its jobs', ``--cfg``'s,
    the compose API's) take their defaults list and its composition from the cache when it
    has them, and store them when composed.  Outside Hydra 1.3 (whose composition
    :func:`_compose` follows) nothing changes."""
    import hydra
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    directory = cache_directory()
    if directory is None or not hydra.__version__.startswith("1.3."):
        yield
        return
    composing = ConfigLoaderImpl._load_configuration_impl

    def load_configuration(self: ConfigLoaderImpl, config_name: str | None,
                           overrides: list[str], run_mode: Any, from_shell: bool = True,
                           validate_sweep_overrides: bool = True) -> Any:
        return _compose(self, directory, config_name, overrides, run_mode, from_shell,
                        validate_sweep_overrides)

    ConfigLoaderImpl._load_configuration_impl = load_configuration  # type: ignore[method-assign]
    try:
        yield
    finally:
        ConfigLoaderImpl._load_configuration_impl = composing  # type: ignore[method-assign]
