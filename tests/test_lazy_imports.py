"""The app's module imports nothing a run without a fit or a figure does not use, and a
default minimal run imports no scipy at all.

A run's first result costs its imports (docs/speed.md): scipy (any submodule brings about
0.3 s of CPU of scipy's own set-up; scipy.optimize and scipy.interpolate more), the fitting
layer and its uncertainty modules, matplotlib, numba and nevergrad are loaded where they
are used; so are the optimizers, the executors (multiprocessing, concurrent.futures), the
schemes a run does not march with, the closure-free moments (``orientflow.odf``), the
figure and report requests of a fit (``orientflow.experiment.requests``), the figures'
layout, the laws other than Nadler's and statistics, and
numpy.ma, which np.quantile, np.median and np.unique import on first use, is not loaded at
all.  One fresh interpreter (imports are process-wide, so an in-process check would see
what earlier tests loaded).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from orientflow import laws
from orientflow.gradients import (
    ABSOLUTE_NORMAL_QUANTILES,
    _absolute_normal_quantile,
    linear_quantile,
    median,
)
from orientflow.schemes.registry import _WHERE, SCHEMES

LOADED_ON_USE = ("scipy", "matplotlib", "numba", "nevergrad", "orientflow.fitting.driver",
                 "orientflow.fitting.uncertainty", "orientflow.figures.fits",
                 "orientflow.uncertainty_report", "orientflow.optimizers",
                 "orientflow.fitting.executors", "multiprocessing", "concurrent.futures",
                 "orientflow.odf", "orientflow.schemes.implicit",
                 "orientflow.schemes.linearised", "orientflow.schemes.explicit",
                 "orientflow.schemes.fsolve", "numpy.typing", "statistics",
                 "orientflow.experiment.requests", "orientflow.laws.linear_zeta",
                 "orientflow.laws.flow_type", "orientflow.laws.spline",
                 "orientflow.figures.layout")
# What a default run's gradient, march and inlet estimate used to import from scipy, and
# what its noise estimate, measurement check and inlet grid used to import from numpy.
NOT_ON_A_DEFAULT_RUN = ("scipy.ndimage", "scipy.special", "scipy.sparse", "scipy.linalg",
                        "scipy.optimize", "numpy.ma", "orientflow.optimizers",
                        "multiprocessing", "orientflow.schemes.implicit", "statistics",
                        "orientflow.experiment.requests", "orientflow.laws.linear_zeta")


def test_importing_the_app_or_a_minimal_run_loads_no_scipy_fitting_plotting_or_compiling(
        tmp_path):
    script = (
        "import json, sys, orientflow.app\n"
        f"after_import = [m for m in {LOADED_ON_USE!r} if m in sys.modules]\n"
        "from orientflow.app import compose_config, run\n"
        "cfg, choices = compose_config(['output=minimal'])\n"
        f"run(cfg, {str(tmp_path / 'run')!r}, choices)\n"
        f"after_run = [m for m in {NOT_ON_A_DEFAULT_RUN!r} if m in sys.modules]\n"
        "print(json.dumps([after_import, after_run]))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, cwd=tmp_path)
    after_import, after_run = json.loads(done.stdout.splitlines()[-1])
    assert after_import == []
    # The default run: noise estimate, smoothing and projection of the default gradient,
    # the semi-Lagrangian march, the inlet-fraction estimate (its 11 solves), the scores.
    assert after_run == []
    assert (tmp_path / "run" / "result.h5").is_file()


def test_the_scheme_table_names_each_class_by_its_own_name():
    assert list(SCHEMES) == list(_WHERE)
    for name, cls in SCHEMES.items():
        assert cls.name == name
        assert cls.__module__ == f"orientflow.schemes.{_WHERE[name][0]}"
    assert "no_such_scheme" not in SCHEMES
    with pytest.raises(KeyError):
        SCHEMES["no_such_scheme"]


@pytest.mark.parametrize("size", [1, 2, 3, 10, 11, 4096, 4097])
def test_quantile_and_median_are_numpys_to_the_last_bit(size):
    # They replace np.quantile and np.median (which import numpy.ma) in the noise estimate
    # and the measurement check, so they must give the same floats, not merely close ones.
    rng = np.random.default_rng(size)
    cases = [rng.normal(size=size), np.abs(rng.standard_cauchy(size)),
             np.round(rng.normal(size=size), 1)]  # ties
    if size > 2:
        cases.append(np.where(np.arange(size) == size // 2, np.inf, cases[0]))
        cases.append(np.where(np.arange(size) == 1, np.nan, cases[0]))
    with np.errstate(invalid="ignore"):  # inf - inf next to the infinite value, in both
        for values in cases:
            assert np.array_equal(median(values), np.median(values), equal_nan=True)
            for q in (0.0, 0.1, 0.5, 0.9, 0.999, 1.0, *rng.random(5)):
                assert np.array_equal(linear_quantile(values, q), np.quantile(values, q),
                                      equal_nan=True), q


def test_the_precomputed_normal_quantiles_are_the_standard_librarys():
    for q, value in ABSOLUTE_NORMAL_QUANTILES.items():
        assert value == _absolute_normal_quantile(q)


def test_the_laws_loaded_on_first_use_are_the_classes_of_their_modules():
    for name, module in laws.ON_FIRST_USE.items():
        cls = getattr(laws, name)
        assert (cls.__name__, cls.__module__) == (name, module)
    with pytest.raises(AttributeError):
        laws.NoSuchLaw  # noqa: B018
