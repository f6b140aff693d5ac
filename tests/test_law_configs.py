"""Law defaults live in one place, the law class: every YAML of ``conf/law/`` (and of the
example plugin) states exactly the class's parameters with their defaults, and its other
keys are the constructor's keyword options at their defaults.

A YAML that drifts from its class would make ``orientflow law=X`` run other values than
``X()`` in Python; this test names the key and both values.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

import pytest
from omegaconf import OmegaConf

import orientflow.laws
from orientflow.laws.base import Law

ROOT = Path(__file__).resolve().parents[1]
LAW_YAMLS = sorted((ROOT / "conf" / "law").glob("*.yaml"))
PLUGIN_YAMLS = sorted(ROOT.glob("plugins/*/src/*/conf/law/*.yaml"))


def _law_class(target: str) -> type[Law]:
    module, _, name = target.rpartition(".")
    cls = getattr(importlib.import_module(module), name)
    assert isinstance(cls, type) and issubclass(cls, Law), f"{target} is not a Law"
    return cls


def _keyword_defaults(cls: type[Law]) -> dict[str, object]:
    """The constructor's own keyword options and their defaults (not the parameters)."""
    signature = inspect.signature(cls.__init__)
    return {name: p.default for name, p in signature.parameters.items()
            if name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
            and p.default is not inspect.Parameter.empty}


@pytest.mark.parametrize("path", [*LAW_YAMLS, *PLUGIN_YAMLS],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_yaml_states_the_class_defaults(path):
    cfg = OmegaConf.to_container(OmegaConf.load(path))
    cls = _law_class(cfg.pop("_target_"))
    parameters = {k: v for k, v in cfg.items() if k in cls.parameters}
    options = {k: v for k, v in cfg.items() if k not in cls.parameters}
    assert list(parameters) == list(cls.parameters), (
        f"{path.name}: parameters {list(parameters)}, class {cls.__name__} declares "
        f"{list(cls.parameters)} (same names, same order)")
    for name, value in parameters.items():
        default = cls.parameters[name].default
        assert isinstance(value, (int, float)) and float(value) == default, (
            f"{path.name}: {name} = {value!r}, {cls.__name__} default {default!r}")
    keyword = _keyword_defaults(cls)
    assert set(options) <= set(keyword), (
        f"{path.name}: {sorted(set(options) - set(keyword))} are neither parameters nor "
        f"options of {cls.__name__}")
    for name, value in options.items():
        assert value == keyword[name], (
            f"{path.name}: {name} = {value!r}, {cls.__name__} default {keyword[name]!r}")
    assert set(keyword) <= set(options), (
        f"{path.name}: states no value for the option(s) {sorted(set(keyword) - set(options))}"
        f" of {cls.__name__}")


def test_every_shipped_law_has_a_yaml():
    targets = {OmegaConf.load(p)._target_ for p in LAW_YAMLS}
    shipped = {f"orientflow.laws.{name}" for name in orientflow.laws.__all__
               if isinstance(getattr(orientflow.laws, name), type)
               and issubclass(getattr(orientflow.laws, name), Law)
               and getattr(orientflow.laws, name) is not Law}
    assert shipped <= targets, f"laws without a conf/law YAML: {sorted(shipped - targets)}"
