"""The optimizer plug-ins on analytic objectives: minima, bounds, budget, seeds, batches."""

from __future__ import annotations

import time

import numpy as np
import pytest

from orientflow.figures import plot_convergence
from orientflow.optimizers import CMA, OPTIMIZERS, NelderMead


def shifted_quadratic(x: np.ndarray) -> float:
    """Minimum 0 at (0.7, -1.3, 2.1), anisotropic so that scaling matters."""
    return float(np.sum(np.array([1.0, 10.0, 0.1]) * (x - np.array([0.7, -1.3, 2.1])) ** 2))


LOWER, UPPER = np.full(3, -5.0), np.full(3, 5.0)
MINIMUM = np.array([0.7, -1.3, 2.1])


# (class, options): built in the test, not when the module is collected -- CMA's constructor
# imports nevergrad, about 2 s of CPU that every xdist worker paid while collecting.
@pytest.mark.parametrize(("cls", "options"), [
    (NelderMead, {"budget": 600, "tol": 1e-12, "xtol": 1e-8}),
    (CMA, {"budget": 900, "tol": 1e-12, "xtol": 1e-8, "seed": 3})], ids=["NelderMead", "CMA"])
def test_finds_minimum_of_quadratic(cls, options):
    optimizer = cls(**options)
    result = optimizer.optimize(shifted_quadratic, np.zeros(3), LOWER, UPPER)
    assert np.abs(result.best_x - MINIMUM).max() < 1e-3
    assert result.best_value < 1e-6
    # The best point is an evaluated one, and the history is complete and in order.
    history = result.history
    assert history["x"].shape == (result.n_evaluations, 3)
    assert history["value"][np.argmin(history["value"])] == result.best_value
    np.testing.assert_array_equal(history["x"][0], np.zeros(3))
    assert result.n_evaluations <= optimizer.budget


@pytest.mark.parametrize("cls", [NelderMead, CMA])
def test_minimum_on_the_bound_is_found_and_bounds_hold(cls):
    # Unconstrained minimum at x = (0.7, -1.3, 2.1), but the box stops at x2 <= 1.
    upper = np.array([5.0, 5.0, 1.0])
    result = cls(budget=800, tol=1e-12, xtol=1e-9).optimize(
        shifted_quadratic, np.zeros(3), LOWER, upper)
    X = result.history["x"]
    assert np.all(X >= LOWER) and np.all(X <= upper)
    assert abs(result.best_x[2] - 1.0) < 1e-3
    assert np.abs(result.best_x[:2] - MINIMUM[:2]).max() < 1e-2


@pytest.mark.parametrize("cls", [NelderMead, CMA])
def test_budget_is_exact(cls):
    result = cls(budget=37, tol=0.0, xtol=0.0).optimize(shifted_quadratic, np.zeros(3),
                                                        LOWER, UPPER)
    assert result.n_evaluations == 37
    assert result.stop_reason == "budget"


@pytest.mark.parametrize("cls", [NelderMead, CMA])
def test_time_limit_stops_early(cls):
    def slow(x):
        time.sleep(0.01)
        return shifted_quadratic(x)

    # Built before the clock starts: the limit is the search's, not the library's import.
    # And one tiny search first: nevergrad's first CMA search sets itself up (seconds on a
    # loaded machine, 3.2-3.7 s seen at load 11), which the limit checked before each
    # batch cannot cut short; the claim is the limit, not that set-up.
    cls(budget=2).optimize(shifted_quadratic, np.zeros(3), LOWER, UPPER)
    optimizer = cls(budget=10_000, time_limit_s=0.2, tol=0.0, xtol=0.0)
    start = time.perf_counter()
    result = optimizer.optimize(slow, np.zeros(3), LOWER, UPPER)
    elapsed = time.perf_counter() - start
    assert result.stop_reason == "time limit"
    # Not before the limit (a limit read in other units would stop at once) and soon after
    # it.  No lower bound on the evaluations: on a loaded machine the limit can pass before
    # CMA's first batch (0 evaluations, seen at load 25); each one sleeps 10 ms, so the
    # elapsed time bounds their count.
    assert 0.2 < elapsed < 1.0
    assert result.n_evaluations <= elapsed / 0.01 and result.n_evaluations < 60


def test_tolerance_stops_nelder_mead_before_budget():
    result = NelderMead(budget=5000, tol=1e-6, xtol=1e-4).optimize(
        shifted_quadratic, np.zeros(3), LOWER, UPPER)
    assert result.stop_reason == "tolerance"
    assert result.n_evaluations < 1000


def test_cma_same_seed_same_history_other_seed_differs():
    def run(seed):
        return CMA(budget=40, seed=seed).optimize(shifted_quadratic, np.zeros(3), LOWER, UPPER)

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a.history["x"], b.history["x"])
    np.testing.assert_array_equal(a.history["value"], b.history["value"])
    assert not np.array_equal(a.history["x"][1:], c.history["x"][1:])


def test_cma_asks_whole_generations_as_batches():
    batches = []

    class BatchObjective:
        def __call__(self, x):
            raise AssertionError("a batch objective must be called through evaluate_batch")

        def evaluate_batch(self, X):
            batches.append(len(X))
            return [shifted_quadratic(x) for x in X]

    result = CMA(budget=30, popsize=8).optimize(BatchObjective(), np.zeros(3), LOWER, UPPER)
    assert batches == [8, 8, 8, 6]
    assert result.n_evaluations == 30


def test_non_finite_values_do_not_break_the_search():
    def holes(x):
        return np.nan if x[0] > 1.5 else shifted_quadratic(x)

    result = NelderMead(budget=400).optimize(holes, np.zeros(3), LOWER, UPPER)
    assert np.isfinite(result.best_value) and result.best_value < 1e-3


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"budget": 0}, "budget must be a positive"),
    ({"time_limit_s": -1.0}, "time_limit_s must be positive"),
    ({"tol": -1.0}, "tol and xtol must be >= 0"),
    ({"name": "cma"}, "does not match NelderMead"),
])
def test_bad_options_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        NelderMead(**kwargs)


def test_bad_problems_are_named():
    with pytest.raises(ValueError, match="outside the bounds"):
        NelderMead().optimize(shifted_quadratic, np.full(3, 6.0), LOWER, UPPER)
    with pytest.raises(ValueError, match="lower bound must be below"):
        NelderMead().optimize(shifted_quadratic, np.zeros(3), UPPER, LOWER)
    with pytest.raises(ValueError, match="cma needs finite bounds"):
        CMA().optimize(shifted_quadratic, np.zeros(3), np.full(3, -np.inf), UPPER)
    with pytest.raises(ValueError, match="cma needs at least 2 free parameters"):
        CMA().optimize(lambda x: float(x[0] ** 2), np.zeros(1), -np.ones(1), np.ones(1))


def test_nelder_mead_works_with_infinite_bounds():
    result = NelderMead(budget=600, tol=1e-10, xtol=1e-8).optimize(
        shifted_quadratic, np.zeros(3), np.full(3, -np.inf), np.full(3, np.inf))
    assert np.abs(result.best_x - MINIMUM).max() < 1e-3


def test_registry_and_configs_agree():
    from pathlib import Path

    from omegaconf import OmegaConf

    conf = Path(__file__).resolve().parents[1] / "conf" / "optimizer"
    for name, cls in OPTIMIZERS.items():
        cfg = OmegaConf.to_container(OmegaConf.load(conf / f"{name}.yaml"))
        target = cfg.pop("_target_")
        assert target == f"orientflow.optimizers.{cls.__name__}"
        optimizer = cls(**cfg)
        assert optimizer.options()["budget"] == cfg["budget"]


def test_convergence_plot_is_written(tmp_path):
    a = NelderMead(budget=50).optimize(shifted_quadratic, np.zeros(3), LOWER, UPPER)
    b = CMA(budget=50).optimize(shifted_quadratic, np.zeros(3), LOWER, UPPER)
    path = tmp_path / "convergence.png"
    plot_convergence({"nelder_mead": a.history["value"], "cma": b.history["value"]}, path)
    assert path.stat().st_size > 5000
