"""Uncertainty of fits on twins: residuals, flat directions, profiles, bootstrap, executors.

Twins are coarse analytic hoppers (16 x 24 nodes at 8.6 mm, the whole grid scored) measured
from the linear-zeta law ``TRUTH`` with declared Gaussian noise
(:func:`orientflow.fitting.uncertainty.twin_scenes`); the flat direction's coefficient comes
from the scene's own r_g, not from a number written here.  The >= 50-replicate coverage check of the
four-scene joint fit is ``benchmarks/fit_uncertainty.py`` (docs/fitting.md).
"""

from __future__ import annotations

import numpy as np
import pytest

import orientflow
from orientflow.compare import main as compare_main
from orientflow.fitting import uncertainty
from orientflow.fitting.driver import fit
from orientflow.fitting.executors import (
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
)
from orientflow.laws import LinearZeta
from orientflow.optimizers import NelderMead

TRUTH = LinearZeta(lam_a=0.6, lam_b=1.2, psi_a=-0.5, psi_b=-1.0, psi_c=1.1)
RICE, LENTIL = ("rice", 0.634, 10.0), ("lentil", -0.475, 10.0)
SOLVE = {"scheme": "crank_nicolson_linear"}  # twins made and fitted with the same scheme


class Replay(NelderMead):
    """Evaluates given points in order: a fit whose 'optimum' is chosen by the test."""

    name = "nelder_mead"

    def __init__(self, points) -> None:
        super().__init__(budget=len(points))
        self.points = np.atleast_2d(points)

    def _run(self, evaluations, x0, lower, upper):
        evaluations.batch(self.points)
        return "replayed"


@pytest.fixture(scope="module")
def rice():
    return uncertainty.twin_scenes(TRUTH, [RICE], noise=0.02, seed=1, solve_options=SOLVE)


@pytest.fixture(scope="module")
def rice_lentil():
    return uncertainty.twin_scenes(TRUTH, [RICE, LENTIL], noise=0.02, seed=2, solve_options=SOLVE)


def at_truth(scenes, **options):
    return fit(scenes, TRUTH, Replay(TRUTH.vector()), progress_interval_s=None,
               solve_options=SOLVE, **options)


def test_residuals_are_the_terms_of_err_and_e_a(rice):
    (scene,) = rice
    scores = orientflow.score(orientflow.solve(scene, LinearZeta(), **SOLVE), scene)
    err = scores.residuals("err")
    assert err.shape == (scores.n_nodes, 2)
    assert np.abs(err).sum() == pytest.approx(scores.err, rel=1e-12)
    assert np.linalg.norm(scores.residuals("e_a"), axis=1).mean() == pytest.approx(
        scores.e_a, rel=1e-12)
    with pytest.raises(ValueError, match="objective must be"):
        scores.residuals("rmse")


@pytest.mark.parametrize("objective", ["err", "e_a"])
def test_one_grain_flat_direction_is_found_named_and_fixed(rice, objective, caplog):
    result = at_truth(rice, objective=objective)
    local = result.uncertainty
    assert local.ok and local.rank == 4
    (flat,) = local.flat_directions
    r_g = abs(rice[0].r_g)
    np.testing.assert_allclose(flat["vector"], [0, 0, 1, 1, -r_g], atol=1e-6)
    assert flat["name"] == f"psi_a + psi_b - {r_g:.3g} psi_c"
    assert flat["singular_value"] < 1e-6
    assert local.suggest_fix == ["psi_a"] and local.alternatives == [["psi_a", "psi_b",
                                                                      "psi_c"]]
    (warning,) = [w for w in local.warnings() if "is flat" in w]
    assert "psi_a + psi_b - 0.634 psi_c is flat" in warning
    assert "fit.free=[lam_a,lam_b,psi_b,psi_c]" in warning
    assert np.isinf(local.standard_errors[2:]).all()
    assert not local.clipped  # flat ones are unbounded, not clipped at the bounds
    assert np.isfinite(local.standard_errors[:2]).all()
    # Holding the suggested parameter removes the flat direction.
    held = fit(rice, TRUTH, Replay(TRUTH.vector()[[0, 1, 3, 4]]), objective=objective,
               free=["lam_a", "lam_b", "psi_b", "psi_c"], solve_options=SOLVE,
               progress_interval_s=None)
    assert held.uncertainty.rank == 4 and not held.uncertainty.flat


def test_two_grains_determine_all_five(rice_lentil):
    local = at_truth(rice_lentil).uncertainty
    assert local.rank == 5 and not local.flat
    assert not any("is flat" in w for w in local.warnings())
    assert local.condition_number < 1e3
    assert np.all(np.isfinite(local.standard_errors))
    np.testing.assert_allclose(np.diag(local.correlation), 1.0)
    # Independent noise on the twins: no spatial correlation to account for.
    assert local.bandwidth_nodes == 0 and local.n_effective == local.n_residuals
    # Err is an L1 fit: its variance exceeds the least-squares (Gauss-Newton) one.
    assert np.all(local.standard_errors > np.sqrt(np.diag(local.covariance_gauss_newton)))


@pytest.mark.slow
def test_newton_step_points_from_the_truth_to_the_minimum(rice):
    # E_A over two parameters: the noisy data's minimum is near, not at, the truth.
    free = ["lam_a", "lam_b"]
    minimum = fit(rice, TRUTH, NelderMead(budget=150, initial_step=0.01, tol=1e-8, xtol=1e-7),
                  free=free, objective="e_a", solve_options=SOLVE, progress_interval_s=None)
    assert minimum.uncertainty.distance_to_minimum < 0.1
    local = fit(rice, TRUTH, Replay(TRUTH.vector()[:2]), free=free, objective="e_a",
                solve_options=SOLVE, progress_interval_s=None).uncertainty
    moved = minimum.best_law.vector()[:2] - TRUTH.vector()[:2]
    assert np.all(np.abs(local.newton_step - moved) < 0.2 * local.standard_errors)
    # Three standard errors off the minimum: warned.
    off = minimum.best_law.vector()[:2] + [3 * local.standard_errors[0], 0.0]
    far = fit(rice, TRUTH, Replay(off), free=free, objective="e_a", solve_options=SOLVE,
              progress_interval_s=None).uncertainty
    assert far.distance_to_minimum > 2.0
    assert any("standard errors from the minimum" in w for w in far.warnings())


def test_correlated_noise_is_seen_and_shrinks_the_effective_sample():
    (scene,) = uncertainty.twin_scenes(TRUTH, [RICE], noise=0.0, solve_options=SOLVE)
    rng = np.random.default_rng(5)
    # Noise constant over 3 x 3 blocks of nodes: neighbours are correlated.
    blocks = rng.standard_normal((8, 6, 2)).repeat(3, axis=0).repeat(3, axis=1)[:24, :16]
    scene.measurement = scene.measurement.copy()
    scene.measurement[..., 0, 0] += 0.02 * blocks[..., 0]
    scene.measurement[..., 1, 1] -= 0.02 * blocks[..., 0]
    scene.measurement[..., 0, 1] += 0.02 * blocks[..., 1]
    scene.measurement[..., 1, 0] += 0.02 * blocks[..., 1]
    local = fit([scene], TRUTH, Replay(TRUTH.vector()[:2]), free=["lam_a", "lam_b"],
                objective="e_a", solve_options=SOLVE, progress_interval_s=None).uncertainty
    assert local.correlation_lag1 > 0.3
    assert local.bandwidth_nodes >= 2
    assert local.n_effective < 0.5 * local.n_residuals


@pytest.mark.slow
def test_profile_is_flat_exactly_along_the_flat_direction():
    # Noise-free twin: the truth is the global minimum (objective 0), so the profile of a
    # parameter in the flat direction must stay at 0 while another parameter's rises.
    scenes = uncertainty.twin_scenes(TRUTH, [RICE], noise=0.0, solve_options=SOLVE)
    result = at_truth(scenes, objective="e_a")
    optimizer = NelderMead(budget=12, initial_step=0.02)
    flat = uncertainty.profile(result, scenes, "psi_c", optimizer=optimizer,
                               values=TRUTH.psi_c + np.array([-0.2, 0.1, 0.3]),
                               fit_options={"solve_options": SOLVE})
    # Flat to rounding (the law's psi is the same number computed in another order).
    assert np.abs(flat.objective - result.best_value).max() < 1e-10
    # ... along the named direction: psi_a and psi_b move by -d psi_c / |r_g|.
    shift = (flat.values - TRUTH.psi_c) / -abs(scenes[0].r_g)
    np.testing.assert_allclose(flat.others[:, 2] - TRUTH.psi_a, shift, atol=1e-9)
    np.testing.assert_allclose(flat.others[:, 3] - TRUTH.psi_b, shift, atol=1e-9)
    steep = uncertainty.profile(result, scenes, "lam_a", optimizer=optimizer,
                                values=TRUTH.lam_a + np.array([-0.2, 0.2]),
                                fit_options={"solve_options": SOLVE})
    assert steep.objective.min() - result.best_value > 1e-3
    assert np.abs(flat.objective - result.best_value).max() < 1e-7 * (
        steep.objective.min() - result.best_value)
    with pytest.raises(ValueError, match="not a free parameter"):
        uncertainty.profile(result, scenes, "nope", optimizer=optimizer)


def bootstrap(scenes, executor, replicates=2):
    # Two replicates, as many as the workers of the pool or cluster below: enough to see the
    # results come back in order and differ (asserted); a third only queued behind them on
    # a worker (about 2 s of CPU per executor, on no other path).
    base = fit(scenes, TRUTH, Replay(TRUTH.vector()[:2]), free=["lam_a", "lam_b"],
               objective="e_a", solve_options=SOLVE, progress_interval_s=None)
    return uncertainty.parametric_bootstrap(
        base, scenes, optimizer=NelderMead(budget=20, initial_step=0.005),
        n_replicates=replicates, seed=3, executor=executor,
        fit_options={"solve_options": SOLVE})


@pytest.fixture(scope="module")
def serial_bootstrap(rice):
    return bootstrap(rice, SerialExecutor())


@pytest.mark.slow
def test_bootstrap_is_the_same_bit_for_bit_on_every_executor(rice, serial_bootstrap):
    serial = serial_bootstrap
    with ProcessExecutor(2) as executor:
        processes = bootstrap(rice, executor)
    for other in (processes,):
        np.testing.assert_array_equal(other.estimates, serial.estimates)
        np.testing.assert_array_equal(other.standard_errors, serial.standard_errors)
        np.testing.assert_array_equal(other.objective, serial.objective)
    assert serial.sigma == [0.02]  # the declared noise of the twin's provenance
    assert len(np.unique(serial.estimates[:, 0])) == 2  # replicates differ


@pytest.mark.slow
def test_bootstrap_on_a_dask_local_cluster_is_identical(rice, serial_bootstrap):
    pytest.importorskip("distributed")
    serial = serial_bootstrap
    with DaskExecutor(num_workers=2) as executor:
        dask = bootstrap(rice, executor)
    np.testing.assert_array_equal(dask.estimates, serial.estimates)
    np.testing.assert_array_equal(dask.standard_errors, serial.standard_errors)
    np.testing.assert_array_equal(dask.objective, serial.objective)
    assert dask.executor.startswith("dask (local cluster, 2 workers")


@pytest.mark.slow
def test_small_bootstrap_spread_matches_the_local_standard_errors(rice):
    # The four-scene, five-parameter, 50-replicate version is benchmarks/fit_uncertainty.py.
    base = fit(rice, TRUTH, Replay(TRUTH.vector()[:2]), free=["lam_a", "lam_b"],
               solve_options=SOLVE, progress_interval_s=None)
    boot = uncertainty.parametric_bootstrap(
        base, rice, optimizer=NelderMead(budget=30, initial_step=0.01), n_replicates=8,
        seed=11, fit_options={"solve_options": SOLVE})
    ratio = boot.sd / np.median(boot.standard_errors, axis=0)
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
    assert np.all(boot.coverage >= 0.8)
    assert np.all(np.abs(boot.mean - boot.generating) < 2 * boot.sd)


def test_model_table_prefers_the_generating_law(rice_lentil):
    truth = at_truth(rice_lentil)
    wrong = LinearZeta(**{**TRUTH.values, "psi_c": TRUTH.psi_c + 0.3})
    held = fit(rice_lentil, wrong, Replay(wrong.vector()[:2]), free=["lam_a", "lam_b"],
               solve_options=SOLVE, progress_interval_s=None)
    rows = uncertainty.model_rows([uncertainty.model_entry(truth),
                                   uncertainty.model_entry(held)])
    assert [r["n_free"] for r in rows] == [5, 2]
    assert rows[0]["delta_aic"] == 0 and rows[1]["delta_aic"] > 10
    assert rows[0]["rank"] == 5
    assert "| LinearZeta | rice,lentil | mean err |" in uncertainty.models_markdown(rows)


def test_make_executor_names():
    assert isinstance(make_executor("processes", 1), SerialExecutor)
    assert isinstance(make_executor("processes", 2), ProcessExecutor)
    with pytest.raises(ValueError, match="executor must be one of"):
        make_executor("slurm")


@pytest.mark.slow
def test_app_fit_records_uncertainty_checks_and_compare_models(tmp_path, capsys):
    from orientflow import artifacts
    from orientflow.app import compose_config, run

    cfg, choices = compose_config([
        "law=linear_zeta", "optimizer=nelder_mead", "optimizer.budget=6",
        "fit.free=[psi_a,psi_b,psi_c]", "checks.profile=[psi_a]", "checks.profile_points=2",
        "checks.bootstrap=2", "checks.bootstrap_standard_errors=false",
        # The file's inlet as the start (the fit still fits its fraction, the fourth
        # parameter below): the estimate before the fit is not what is checked here.
        "inlet.fraction=keep"])
    path = run(cfg, tmp_path / "run", choices)
    summary = artifacts.read_summary(path)
    local = summary["fit"]["uncertainty"]
    assert local["ok"] and local["flat_directions"] == ["psi_a + psi_b - 0.634 psi_c"]
    assert any("psi_a + psi_b - 0.634 psi_c is flat" in w for w in summary["attrs"]["warnings"])
    import h5py

    with h5py.File(path) as h5:
        # Three law parameters and the scene's inlet fraction, fitted with them.
        assert h5["fit/uncertainty/covariance"].shape == (4, 4)
        assert h5["fit/profiles/psi_a/objective"].shape == (2,)
        assert h5["fit/bootstrap/estimates"].shape == (2, 3)
    for name in ("uncertainty.md", "profiles.png", "bootstrap_pairs.png"):
        assert (tmp_path / "run" / name).exists()
    assert compare_main(["--models", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| LinearZeta | rice_10mm | mean err |" in out and "AIC" in out


# -- honest at the edges ------------------------------------------------------------------
THREE = ["lam_a", "lam_b", "psi_c"]  # determined by one grain (no flat direction)


class EdgedLinearZeta(LinearZeta):
    """LinearZeta whose model fails to solve for psi_c below ``EDGE`` (psi made strongly
    negative drives A out of the realisable set): a fit resting on the edge of the region
    where the model solves, as Nelder-Mead fits that lean on the failure penalty do."""

    EDGE = TRUTH.psi_c - 1e-6  # within one difference step (about 7e-6 here)

    def compute(self, x):
        lam, psi = super().compute(x)
        return lam, (psi - 50.0 if self.values["psi_c"] < self.EDGE else psi)


def test_local_uncertainty_at_the_edge_of_the_solvable_region(rice):
    # The README's thesis fit stopped where one difference step fails to solve; the local
    # uncertainty then gave up (n_residuals 0) and the model table divided by it.
    edged = EdgedLinearZeta(**TRUTH.values)
    z = TRUTH.vector()[[0, 1, 4]]
    result = fit(rice, edged, Replay(z), free=THREE, solve_options=SOLVE,
                 progress_interval_s=None)
    local = result.uncertainty
    assert local.ok, local.message
    assert local.solve_edge == ["psi_c"] and list(local.failing_side) == [0, 0, -1]
    assert any("edge of the region where the model solves" in w for w in local.warnings())
    # One-sided second-order differences on the solvable side: the same s.e. as the plain
    # law's central ones, to the O(h^2) difference error (h ~ 7e-6; 2 % is generous).
    plain = fit(rice, TRUTH, Replay(z), free=THREE, solve_options=SOLVE,
                progress_interval_s=None).uncertainty
    np.testing.assert_allclose(local.standard_errors, plain.standard_errors, rtol=0.02)
    (row,) = uncertainty.model_rows([uncertainty.model_entry(result)])
    assert row["n_residuals"] == plain.n_residuals and np.isfinite(row["aic"])


def test_a_failed_local_uncertainty_leaves_the_model_row_blank(rice):
    result = fit(rice, TRUTH, Replay(TRUTH.vector()[[0, 1, 4]]), free=THREE,
                 solve_options=SOLVE, progress_interval_s=None, uncertainty=False)
    from orientflow.fitting.uncertainty.local import LocalUncertainty

    result.uncertainty = LocalUncertainty(THREE, TRUTH.vector()[[0, 1, 4]], "err", ok=False,
                                          message="forced")
    (row,) = uncertainty.model_rows([uncertainty.model_entry(result)])
    assert np.isnan(row["n_residuals"]) and np.isnan(row["aic"])
    # Its table says why instead of failing (the coverage benchmark printed it).
    assert result.uncertainty.table_markdown() == "local uncertainty not computed: forced\n"


def test_a_stalled_fit_flags_its_standard_errors(rice):
    def local_at(z):
        return fit(rice, TRUTH, Replay(z), free=THREE, objective="e_a", solve_options=SOLVE,
                   progress_interval_s=None).uncertainty

    # The noisy data's minimum is over a standard error from the truth; four steps to the
    # minimum of the local model (E_A is smooth) land next to it (measured distances 0.85,
    # 2.20, 2.52, 0.80, 0.089: the first steps overshoot).
    at = local_at(TRUTH.vector()[[0, 1, 4]])
    for _ in range(4):
        at = local_at(at.estimate + at.newton_step)
    assert at.distance_to_minimum < 0.3
    assert at.standard_errors_valid and "NOT VALID" not in at.summary()
    far = local_at(at.estimate + [3 * at.standard_errors[0], 0.0, 0.0])
    assert far.distance_to_minimum > 1.5 and not far.standard_errors_valid
    assert "NOT VALID" in far.summary() and "NOT VALID" in far.table_markdown()
    assert any("NOT VALID" in w for w in far.warnings())
    assert far.scalars()["standard_errors_valid"] is False


# Rice's lam at zeta = 0 is r_g lam_b: a truth with lam_b just inside 1 / r_g lies on the
# eq. 3.20 edge, and its 95 % interval in lam_b would reach beyond it.
EDGE = LinearZeta(**{**TRUTH.values, "lam_b": 0.999 / RICE[1]})


@pytest.fixture(scope="module")
def rice_edge():
    return uncertainty.twin_scenes(EDGE, [RICE], noise=0.02, seed=4, solve_options=SOLVE)


class ReplayLeastSquares(Replay):
    """A replay the fit driver takes for a least-squares fit (its local uncertainty uses the
    least-squares estimator)."""

    needs_residuals = True


def test_intervals_stop_at_the_eq320_boundary(rice_edge):
    r_g, edge, scenes = RICE[1], EDGE, rice_edge
    z = edge.vector()[[0, 1, 4]]
    local = fit(scenes, edge, Replay(z), free=THREE, constraints="penalty",
                solve_options=SOLVE, progress_interval_s=None).uncertainty
    assert local.ok and local.eq320_violation == 0 and local.at_constraint
    assert local.clipped == {"lam_b": "eq. 3.20"}
    upper = local.interval[1, 1]
    # Bisection to 2^-40 of the half-width: the boundary 1 / r_g to well under 1e-6.
    assert upper == pytest.approx(1.0 / r_g, abs=1e-6)
    assert upper < local.estimate[1] + 1.96 * local.standard_errors[1]
    assert any("forbids" in w for w in local.warnings())
    assert "intervals clipped: lam_b (at eq. 3.20)" in local.summary()
    assert any("eq. 3.20 boundary" in w for w in local.warnings())
    # The constraint's outward gradient is along +lam_b (d violation / d lam_b = r_g), and
    # the Newton step of a constrained fit stops at the boundary, not beyond it (linearised
    # there: exact for a law linear in lam_b, up to rounding).
    assert local.constraint_gradient[1] == pytest.approx(r_g, rel=1e-6)
    np.testing.assert_allclose(local.constraint_gradient[[0, 2]], 0.0)
    stepped = LinearZeta(**{**edge.values,
                            **dict(zip(THREE, z + local.newton_step, strict=True))})
    assert stepped.eq320_violation([r_g]) < 1e-9


def beyond_eq320_unflagged(local, law, r_g):
    """Interval ends (parameter, side) that reach beyond eq. 3.20 with no word about it."""
    warned = any("violates thesis eq. 3.20" in w for w in local.warnings())
    out = []
    for j, name in enumerate(local.parameter_names):
        for side in (0, 1):
            end = local.estimate.copy()
            end[j] = local.interval[j, side]
            crosses = LinearZeta(**{**law.values, **dict(zip(local.parameter_names, end,
                                                               strict=True))}
                                 ).eq320_violation([r_g]) > 0
            if crosses and not warned and "eq. 3.20" not in local.clipped.get(name, ""):
                out.append((name, side))
    return out


def test_least_squares_estimator_takes_eq320_as_the_fit_does(rice_edge):
    r_g, scenes = RICE[1], rice_edge
    z = EDGE.vector()[[0, 1, 4]]

    def local_at(point):
        return fit(scenes, EDGE, ReplayLeastSquares(point), free=THREE, constraints="penalty",
                   solve_options=SOLVE, progress_interval_s=None).uncertainty

    # At the admissible truth the penalty is a one-sided wall: a bound, as for Nelder-Mead.
    on = local_at(z)
    assert on.estimator == "least_squares" and not on.constraint_in_estimator
    assert on.clipped == {"lam_b": "eq. 3.20"}
    assert on.interval[1, 1] == pytest.approx(1.0 / r_g, abs=1e-6)
    assert beyond_eq320_unflagged(on, EDGE, r_g) == []
    # Where a penalty fit rests, beyond the boundary (violation 1e-3), the penalty residual
    # is smooth and enters the estimator: its Newton step goes back to the boundary (the
    # penalty is stiff: a violation of 1 / constraint_weight costs a failed fit).
    beyond_z = z + [0.0, 0.002 / r_g, 0.0]
    beyond = local_at(beyond_z)
    assert beyond.eq320_violation == pytest.approx(0.001, rel=1e-6)
    assert beyond.constraint_in_estimator and beyond.scalars()["constraint_in_estimator"]
    stepped = LinearZeta(**{**EDGE.values, **dict(zip(THREE, beyond_z + beyond.newton_step,
                                                      strict=True))})
    assert stepped.eq320_violation([r_g]) < 0.01 * beyond.eq320_violation
    assert any("violates thesis eq. 3.20" in w for w in beyond.warnings())
    assert beyond_eq320_unflagged(beyond, EDGE, r_g) == []
    # Without the penalty in the estimator the same point would look stalled towards the
    # boundary by the data alone; with it the stiff direction is tight.
    assert beyond.standard_errors[1] < on.standard_errors[1]


def test_profile_interval_from_its_own_minimum_and_its_flags():
    from orientflow.fitting.uncertainty.profiles import Profile

    values = np.linspace(-1.0, 1.0, 9)
    # A parabola with minimum 0 at 0.25, while the fit claims 0.5 at 0: not at the minimum.
    profile = Profile("psi_c", values, (values - 0.25) ** 2, np.zeros((9, 3)), best_value=0.5)
    profile.locate(0.2)
    assert profile.minimum == 0.0 and profile.minimum_at == 0.25 and profile.below_fit
    # The parabola crosses 0.2 between grid points 0 and -0.25 (0.0625, 0.25) and between
    # 0.5 and 0.75: linear interpolation puts the ends 0.1375 / 0.1875 of a spacing out.
    share = (0.2 - 0.0625) / (0.25 - 0.0625)
    assert profile.interval == pytest.approx((-0.25 * share, 0.5 + 0.25 * share), abs=1e-12)
    assert not profile.open_lower and not profile.open_upper
    assert any("below the fit's value" in w for w in profile.warnings())
    wide = Profile("psi_c", values, 0.01 * values ** 2, np.zeros((9, 3)), best_value=0.0)
    wide.locate(0.25)
    assert wide.interval == (-1.0, 1.0) and wide.open_lower and wide.open_upper
    assert not wide.below_fit
    assert any("runs to the lower and upper end" in w for w in wide.warnings())


def test_least_squares_profile_has_an_interval_from_the_sum_of_squares(rice):
    from scipy.stats import chi2

    from orientflow.optimizers import LeastSquares

    result = fit(rice, TRUTH, ReplayLeastSquares(TRUTH.vector()[[0, 1, 4]]), free=THREE,
                 solve_options=SOLVE, progress_interval_s=None)
    local = result.uncertainty
    assert local.estimator == "least_squares"
    se = local.standard_errors[0]
    optimizer = LeastSquares(budget=30)
    wide = uncertainty.profile(result, rice, "lam_a", optimizer=optimizer, points=3,
                               width=3.0, fit_options={"solve_options": SOLVE})
    assert wide.quantity == "sum of squares"
    # The noise estimate from the lowest sum of squares, the chi-square quantile, and the
    # sandwich's correction of the parameter's variance (of order 1 on this twin).
    assert 0.0 < wide.noise_variance < 1e-2 and 0.3 < wide.inflation < 3.0
    assert wide.threshold == pytest.approx(chi2.ppf(0.95, 1) * wide.noise_variance
                                           * wide.inflation, rel=1e-12)
    # Within the grid, around the profile's own minimum, closed at both ends.
    assert wide.values[0] < wide.interval[0] <= wide.minimum_at <= wide.interval[1] \
        < wide.values[-1]
    assert not (wide.open_lower or wide.open_upper)
    assert wide.minimum == pytest.approx(wide.objective.min())
    # A grid far narrower than the interval: flagged open at both ends.
    narrow = uncertainty.profile(result, rice, "lam_a", optimizer=optimizer,
                                 values=TRUTH.lam_a + 0.1 * se * np.array([-1.0, 1.0]),
                                 fit_options={"solve_options": SOLVE})
    assert narrow.open_lower and narrow.open_upper
    assert any("runs to the lower and upper end" in w for w in narrow.warnings())


def test_residual_maps_are_the_single_solves_bit_for_bit(rice):
    """The local uncertainty's Jacobian solves march as one batch (and reuse the fit's
    remembered solves); each map must be exactly what a single solve of that law gives, so
    batching cannot change a standard error."""
    from orientflow.fitting.objective import FitObjective
    from orientflow.schemes.march import solve
    from orientflow.scores import score

    law = TRUTH
    with FitObjective(rice, law, list(law.parameters), objective="err", reduce="mean",
                      solve_options=[SOLVE], constraints="none", constraint_weight=1.0,
                      failure_penalty=None, num_workers=1,
                      progress_interval_s=None) as objective:
        z = objective.start_vector()
        points = np.array([z, z + 1e-3, z - 2e-3])
        objective.evaluate_residuals(points[:1])  # as least squares does: remembered
        maps = objective.residual_maps(points)
        for k, point in enumerate(points):
            scene = rice[0]
            solution = solve(scene, law.with_vector(objective.full_vector(point)),
                             **SOLVE, compiled=True)
            scores = score(solution, scene)
            expected = np.full((*scene.shape, 2), np.nan)
            expected[scores.scored] = scores.residuals("err")
            np.testing.assert_array_equal(maps[k][0], expected)
        assert objective.n_solves == len(points)


def test_hac_sum_by_window_sums_is_the_sum_over_lags():
    """The correlation-robust middle of the sandwich, computed from window sums, equals the
    Bartlett-weighted sum over every 2D lag written out (the form it replaced), to rounding:
    both add the same products, so 1e-12 relative is rounding of sums of ~1e4 terms."""
    from orientflow.fitting.uncertainty.covariance import hac_sum

    def over_lags(g_map: np.ndarray, bandwidth: int) -> np.ndarray:
        ny, nx, p = g_map.shape
        one = 1.0 - np.abs(np.arange(-bandwidth, bandwidth + 1)) / (bandwidth + 1.0)
        total = np.zeros((p, p))
        for dy in range(-bandwidth, bandwidth + 1):
            for dx in range(-bandwidth, bandwidth + 1):
                a = g_map[max(dy, 0):ny + min(dy, 0), max(dx, 0):nx + min(dx, 0)]
                b = g_map[max(-dy, 0):ny + min(-dy, 0), max(-dx, 0):nx + min(-dx, 0)]
                total += one[dy + bandwidth] * one[dx + bandwidth] * np.einsum(
                    "yxi,yxj->ij", a, b)
        return 0.5 * (total + total.T)

    rng = np.random.default_rng(7)
    for shape, bandwidth in [((5, 7, 3), 0), ((9, 6, 2), 3), ((30, 40, 4), 10)]:
        g_map = rng.standard_normal(shape)
        g_map[rng.random(shape[:2]) < 0.3] = 0.0  # unscored nodes
        expected = over_lags(g_map, bandwidth)
        np.testing.assert_allclose(hac_sum(g_map, bandwidth), expected, rtol=1e-12,
                                   atol=1e-12 * np.abs(expected).max())
