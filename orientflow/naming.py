"""Names of runs by what differs: the Hydra overrides of a run in a short readable form.

A run directory is named ``<time>_<scene>_<law>_<scheme>`` plus the run's other overrides,
e.g. ``..._linear_zeta_crank_nicolson_linear_lam_a=0.5``; a sweep directory carries what it
sweeps, e.g. ``<time>_multirun_lam_a=0.1,0.5,1.0``.  The same short form labels rows and
figures in ``orientflow-compare`` (:mod:`orientflow.compare`).

The resolvers ``orientflow_overrides`` (one job) and ``orientflow_sweep`` (a sweep) are
registered on import; ``conf/config.yaml`` uses them in ``hydra.run.dir`` and
``hydra.sweep.dir``/``subdir``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from omegaconf import OmegaConf

# Groups that the fixed part of a run's name already shows (scene label, law, scheme).
NAMED_BY_CHOICE = ("scene", "scene.names", "scene.label", "law", "scheme")
# Longest suffix of overrides in a directory name, characters; more items become "+N_more".
MAX_SUFFIX = 100
MAX_VALUE = 48
ITEM_SEPARATOR = "+"


@dataclass(frozen=True)
class OverrideItem:
    """One command-line override: ``key`` (dotted, or a group such as ``law``), ``value``
    as written (a sweep's values joined by commas), and whether it was a sweep."""

    key: str
    value: str
    sweep: bool = False
    deleted: bool = False


def parse_overrides(overrides: Iterable[str]) -> list[OverrideItem]:
    """The overrides of Hydra's command-line syntax as :class:`OverrideItem` (in order).

    Hydra's own keys (``hydra.*``, ``hydra/launcher=...``) are dropped: they say how a run
    was launched, not what was run.  Text Hydra's parser refuses is kept as written.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    parser = OverridesParser.create()
    items = []
    for text in overrides:
        text = str(text)
        try:
            override = parser.parse_override(text)
        except HydraException:
            key, _, value = text.lstrip("+~").partition("=")
            items.append(OverrideItem(key, value))
            continue
        key = override.key_or_group
        if key == "hydra" or key.startswith(("hydra.", "hydra/")):
            continue
        if override.is_sweep_override():
            value = ",".join(override.sweep_string_iterator())
        elif override.is_delete():
            value = ""
        else:
            value = override.get_value_element_as_str()
        items.append(OverrideItem(key, value, override.is_sweep_override(),
                                  override.is_delete()))
    return items


def short_keys(keys: Sequence[str]) -> dict[str, str]:
    """Short display names of dotted keys: the last component (``law.lam_a`` -> ``lam_a``)
    where that is unique among ``keys``, else the whole key."""
    last = {key: key.rsplit(".", 1)[-1] for key in keys}
    counts: dict[str, int] = {}
    for name in last.values():
        counts[name] = counts.get(name, 0) + 1
    return {key: last[key] if counts[last[key]] == 1 else key for key in keys}


def _clean(value: str) -> str:
    """A value safe in a file name: no path separators, quotes or spaces, at most
    :data:`MAX_VALUE` characters."""
    value = re.sub(r"[\s'\"]", "", value).replace("/", "_").replace("\\", "_")
    return value if len(value) <= MAX_VALUE else value[: MAX_VALUE - 1] + "~"


def label(items: Sequence[OverrideItem], skip: Sequence[str] = ()) -> str:
    """``lam_a=0.5+x_order=2``: the items but those whose key is in ``skip``, short keys,
    at most :data:`MAX_SUFFIX` characters (the rest counted as ``+N_more``)."""
    kept = [item for item in items if item.key not in skip]
    names = short_keys([item.key for item in kept])
    parts = [f"~{names[i.key]}" if i.deleted else f"{names[i.key]}={_clean(i.value)}"
             for i in kept]
    text = ""
    for n, part in enumerate(parts):
        candidate = part if not text else f"{text}{ITEM_SEPARATOR}{part}"
        if len(candidate) > MAX_SUFFIX:
            return f"{text}{ITEM_SEPARATOR}{len(parts) - n}_more" if text else part[:MAX_SUFFIX]
        text = candidate
    return text


def _as_list(overrides: object) -> list[str]:
    if overrides is None:
        return []
    if OmegaConf.is_config(overrides):
        overrides = OmegaConf.to_container(overrides, resolve=True)
    if isinstance(overrides, str):
        return [overrides]
    if not isinstance(overrides, Iterable):
        raise TypeError(f"overrides must be a list of strings, got {overrides!r}")
    return [str(o) for o in overrides]


def job_suffix(overrides: object) -> str:
    """``_<overrides>`` for a run's directory name (empty when nothing but the scene, law
    and scheme, which the name shows anyway, was overridden)."""
    text = label(parse_overrides(_as_list(overrides)), skip=NAMED_BY_CHOICE)
    return f"_{text}" if text else ""


def sweep_suffix(overrides: object) -> str:
    """``_<what is swept and set>`` for a sweep directory's name, e.g.
    ``_law=nadler,linear_zeta+lam_a=0.1,0.5`` (empty with no override).

    Registered with OmegaConf's cache, which keys on the argument as written
    (``${hydra:overrides.task}``), not on its value: the first resolution, in the sweep
    itself, is the one every job reuses (Hydra copies the sweep's cache into each job's
    config, whose own ``hydra.overrides.task`` holds only that job's values).
    """
    text = label(parse_overrides(_as_list(overrides)))
    return f"_{text}" if text else ""


if not OmegaConf.has_resolver("orientflow_overrides"):
    OmegaConf.register_new_resolver("orientflow_overrides", job_suffix)
if not OmegaConf.has_resolver("orientflow_sweep"):
    OmegaConf.register_new_resolver("orientflow_sweep", sweep_suffix, use_cache=True)
