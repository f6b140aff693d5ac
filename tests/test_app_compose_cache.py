"""The cache of composed configs (orientflow.experiment.compose_cache): a config read from it
is the one Hydra composes, and it is composed again whenever anything it is made of
changed."""

from __future__ import annotations

import importlib
import sys
import time

import pytest
from hydra import compose, initialize_config_module
from omegaconf import DictConfig, ListConfig, OmegaConf

from orientflow.experiment import compose_cache
from orientflow.experiment import config as _schema  # noqa: F401  (stores orientflow_schema)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    directory = tmp_path / "cache"
    monkeypatch.setenv(compose_cache.CACHE_VARIABLE, str(directory))
    return directory


def _entries(directory):
    return sorted(directory.glob("*.pickle")) if directory.exists() else []


def _nodes(node, path=""):
    """Every node's path with its type, flags and typing metadata (what YAML does not show)."""
    meta = node._metadata
    yield path, type(node).__name__, dict(meta.flags), meta.ref_type, meta.optional, \
        getattr(meta, "object_type", None), getattr(meta, "element_type", None)
    if isinstance(node, DictConfig) and not node._is_missing() and not node._is_none():
        for key in node.keys():
            yield from _nodes(node._get_node(key), f"{path}.{key}")
    elif isinstance(node, ListConfig) and not node._is_missing() and not node._is_none():
        for index in range(len(node)):
            yield from _nodes(node._get_node(index), f"{path}[{index}]")


def _compose(module, overrides, cached=True):
    with initialize_config_module(config_module=module, version_base="1.3"):
        if not cached:
            return compose("config", overrides=overrides, return_hydra_config=True)
        with compose_cache.cached_composition():
            return compose("config", overrides=overrides, return_hydra_config=True)


def _same(first, second):
    assert OmegaConf.to_yaml(first) == OmegaConf.to_yaml(second)
    assert list(_nodes(first)) == list(_nodes(second))


def test_a_cached_composition_is_the_one_hydra_composes(cache):
    # The first composes and stores the defaults list's composition; the second, with
    # other values (and the same group choices), reads it and applies its own values.
    first = ["law=linear_zeta", "output=minimal", "law.lam_a=0.5", "hydra.run.dir=/tmp/a",
             "hydra.job.env_copy=[HOME]"]
    second = ["law=linear_zeta", "output=minimal", "law.lam_a=0.7", "hydra.run.dir=/tmp/b",
              "+fit.extra=1"]
    assert _compose("orientflow.conf", first).hydra.job.env_set.HOME
    assert len(_entries(cache)) == 1
    read = _compose("orientflow.conf", second)
    assert len(_entries(cache)) == 1
    _same(read, _compose("orientflow.conf", second, False))
    assert read.law.lam_a == 0.7 and read.hydra.run.dir == "/tmp/b"


@pytest.fixture
def package(tmp_path, monkeypatch):
    """A config package of its own (``pkg://``), whose files a test may change."""
    root = tmp_path / "orientflow_cache_probe"
    (root / "part").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "config.yaml").write_text("defaults:\n  - part: one\n  - _self_\n"
                                      "value: 1\nstamp: ${now:%H-%M-%S.%f}\n")
    (root / "part" / "one.yaml").write_text("size: 1\n")
    (root / "part" / "two.yaml").write_text("size: 2\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    # Each test's own package of that name, not one an earlier test imported.
    monkeypatch.delitem(sys.modules, root.name, raising=False)
    importlib.invalidate_caches()
    yield root
    sys.modules.pop(root.name, None)


def test_a_changed_config_file_is_composed_again(cache, package):
    assert _compose(package.name, [])["part"]["size"] == 1
    assert _compose(package.name, ["value=3"]).value == 3  # read from the cache
    assert len(_entries(cache)) == 1
    (package / "part" / "one.yaml").write_text("size: 10\n")
    assert _compose(package.name, [])["part"]["size"] == 10
    assert len(_entries(cache)) == 2
    # A group choice is part of the key; an entry that cannot be read is composed again.
    assert _compose(package.name, ["part=two"])["part"]["size"] == 2
    for entry in _entries(cache):
        entry.write_bytes(b"not a pickle")
    assert _compose(package.name, ["part=two"])["part"]["size"] == 2


def test_a_cached_config_resolves_now_when_it_is_read(cache, package):
    stamp = _compose(package.name, []).stamp
    time.sleep(0.002)
    read = _compose(package.name, [])
    assert len(_entries(cache)) == 1
    assert read.stamp != stamp


def test_what_the_key_covers(cache, package):
    sources = [("main", f"pkg://{package.name}")]

    def key(**change):
        arguments = {"sources": sources, "config_name": "config", "group_overrides": [],
                     "skip_missing": False, **change}
        return compose_cache.composition_key(**arguments)

    base = key()
    assert base is not None and key() == base
    assert len({base, key(config_name="other"), key(group_overrides=["part=two"]),
                key(skip_missing=True)}) == 4
    (package / "part" / "three.yaml").write_text("size: 3\n")  # a new option
    assert key() != base
    # The ConfigStore (structured://: typed schemas, Hydra's and its plugins' configs).
    from hydra.core.config_store import ConfigStore

    with_store = [*sources, ("schema", "structured://")]
    stored = key(sources=with_store)
    ConfigStore.instance().store(name="orientflow_cache_probe", node={"a": 1})
    try:
        assert key(sources=with_store) != stored
    finally:
        del ConfigStore.instance().repo["orientflow_cache_probe.yaml"]
    assert key(sources=with_store) == stored
    # A directory source (--config-dir) could be any tree: never cached.
    assert key(sources=[*sources, ("command-line", f"file://{package}")]) is None


def test_the_cache_can_be_turned_off(cache, package, monkeypatch):
    monkeypatch.delenv(compose_cache.CACHE_VARIABLE)
    monkeypatch.setenv("XDG_CACHE_HOME", "relative")  # not a place: never the cwd
    monkeypatch.setenv("HOME", "relative")
    assert compose_cache.cache_directory() is None
    monkeypatch.setenv(compose_cache.CACHE_VARIABLE, "0")
    assert compose_cache.cache_directory() is None
    assert _compose(package.name, []).value == 1
    assert not cache.exists()


def test_the_job_yaml_is_omegaconfs(cache):
    # The record's config_yaml, dumped from plain containers, is the text OmegaConf gives
    # for a tree built from the job's nodes (as the app wrote it before): interpolations,
    # lists and a preset's values included.
    from orientflow.app import compose_config

    cfg, _ = compose_config(["experiment=thesis", "+scene.extra=${law.lam_a}",
                             "fit.free=[lam_a,psi_b]"])
    nodes = OmegaConf.create({key: value for key, value in cfg.items() if key != "hydra"})
    assert _schema.job_yaml(_schema.job_container(cfg)) == OmegaConf.to_yaml(nodes, resolve=True)


def test_an_entry_others_may_write_is_not_unpickled(tmp_path):
    entry = tmp_path / "key.pickle"
    entry.write_bytes(compose_cache.snapshot(OmegaConf.create({"a": 1}), {"part": "one"}))
    entry.chmod(0o600)
    found = compose_cache.read(tmp_path, "key")
    assert found is not None and found[0].a == 1 and found[1] == {"part": "one"}
    entry.chmod(0o666)  # a pickle runs code: another user's, or one anyone may write, is not read
    assert compose_cache.read(tmp_path, "key") is None
