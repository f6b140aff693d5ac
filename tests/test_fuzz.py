"""Fuzz suite (issue 15): a corruption generator over the scene, import and result formats
and ``orientflow-scenes check`` (benchmarks/fuzz_inputs.py), and hypothesis over the app's
``solve``/``fit``/``output`` overrides.  Every input must end in a clear refusal or be
accepted and sane: no traceback, no hang, nothing accepted that is wrong."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra.errors import HydraException
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import orientflow as of
from orientflow import app
from orientflow.errors import ConfigError, OrientflowError
from orientflow.experiment import build, config

ROOT = Path(__file__).resolve().parents[1]


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("fuzz_inputs",
                                                  ROOT / "benchmarks" / "fuzz_inputs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_inputs"] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_corrupt_and_hostile_files_are_refused_clearly_or_accepted_sane(tmp_path):
    fuzz = _fuzz_module()
    outcomes = fuzz.campaign(seed=0, byte_count=12, directory=tmp_path)
    bad = [f"{o.outcome}: {o.source} {o.case.label}: {o.detail}" for o in outcomes
           if o.outcome in fuzz.BAD]
    assert len(outcomes) >= 150
    assert bad == []
    # Every structural mutation was refused, each in one line naming the file.
    structural = [o for o in outcomes if o.case.must_refuse]
    assert len(structural) >= 100 and all(o.outcome == "refused" for o in structural)
    refusals = {o.case.label: o.detail for o in outcomes if not o.cli}
    assert "external link" in refusals["u external link"]
    assert "external file" in refusals["v external storage"]
    assert "virtual dataset" in refusals["u virtual dataset"]
    assert "eigenvalues in [0, 1]" in refusals["A_inlet not positive semi-definite"]
    assert "format_version' must be a positive integer" in refusals["format_version 'one'"]


# -- hypothesis over the app's typed sections ----------------------------------------------
VALUES = st.one_of(
    st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from(["abc", "raise", "mask", "auto", "planar", "err", "e_a", "mean", "sum",
                     "none", "penalty", "hard", "maps", "fields", "scalars", "null", "true",
                     "[lam_a]", "[]", "[angles]", "[nope]", "{lam_a:[0,1]}", "{lam_a:[1,0]}",
                     "{x:3}", "'-1'"]))
KEYS = st.one_of(
    st.sampled_from([f"{section}.{key}" for section in config.SECTIONS
                     for key in config.valid_keys(section)]),
    st.sampled_from(["solve.substep", "fit.num_worker", "output.plot", "solve.vmin"]))
PREFIX = st.sampled_from(["", "+", "++"])


def _value_text(value) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") \
            if math.isinf(value) else repr(value)
    return str(value)


def _sane(cfg) -> None:
    """An accepted config builds its solve options and solves a small scene cleanly."""
    checked = config.validate(cfg)
    solve = checked["solve"]
    assert solve.substeps >= 1 and 0.0 <= solve.v_min < 1.0
    assert checked["fit"].num_workers >= 1 and checked["output"].dpi >= 10
    options = build.solve_options(cfg, build.build_scheme(cfg.scheme))
    scene = of.kinematic_hopper(nx=9, ny=12, spacing=3.0, outlet_width=6.0)
    try:
        solution = of.solve(scene, of.Nadler(), **options)
    except OrientflowError:
        return
    assert np.all(np.isfinite(solution.A))


ATTEMPTS = {"tried": 0, "refused": 0, "accepted": 0}


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(PREFIX, KEYS, VALUES), min_size=1, max_size=3))
@pytest.mark.slow
def test_hostile_overrides_fail_at_composition_or_run_sanely(overrides):
    texts = [f"{prefix}{key}={_value_text(value)}" for prefix, key, value in overrides]
    ATTEMPTS["tried"] += 1
    try:
        cfg, _ = app.compose_config(["scheme=implicit_linear", *texts])
    except ConfigError as error:
        ATTEMPTS["refused"] += 1
        assert "\n" not in str(error)
        return
    except HydraException as error:  # Hydra's own refusal (a type error, a bad override)
        ATTEMPTS["refused"] += 1
        assert str(error)
        return
    ATTEMPTS["accepted"] += 1
    _sane(cfg)


@pytest.mark.slow  # reads what the slow test above counted
def test_the_override_fuzzing_tried_both_refusals_and_acceptances():
    if ATTEMPTS["tried"] == 0:
        pytest.skip("runs after test_hostile_overrides_fail_at_composition_or_run_sanely")
    print(f"override fuzzing: {ATTEMPTS}")
    assert ATTEMPTS["tried"] >= 50 and ATTEMPTS["refused"] > 0 and ATTEMPTS["accepted"] > 0


def test_unknown_keys_are_refused_with_the_valid_keys_listed():
    for override in ("solve.substep=2", "+solve.substep=2", "++fit.num_worker=2",
                     "+output.plot=[angles]"):
        with pytest.raises(ConfigError, match=r"is not an option; \w+ takes "):
            app.compose_config([override])
    with pytest.raises(ConfigError, match="solve.v_min must be >= 0, got -1.0"):
        app.compose_config(["solve.v_min=-1"])
    with pytest.raises(ConfigError, match="fit.bounds.lam_a must have lower < upper"):
        app.compose_config(["fit.bounds={lam_a:[1,0]}"])
    cfg, _ = app.compose_config(["fit.bounds={lam_a:[0,1]}", "solve.max_courant=2"])
    assert cfg.fit.bounds == {"lam_a": [0, 1]} and cfg.solve.max_courant == 2.0
