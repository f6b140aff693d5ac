"""Compiled row kernels against their numpy oracle, batched marches against separate solves,
and the numpy fallback with numba disabled."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import orientflow as of
from orientflow.schemes import kernels
from orientflow.schemes.march import solve_batch

needs_numba = pytest.mark.skipif(not kernels.enabled(), reason="numba absent or disabled")

# Schemes with a compiled step, with the options they are tested under.
COMPILED = [("explicit", {}), ("semi_lagrangian", {})]


def _laws():
    laws = [of.Nadler(), of.LinearZeta(), of.LinearZeta(lam_a=0.9, psi_b=0.4)]
    try:
        from orientflow_saturating_law import SaturatingZeta
    except ImportError:
        return laws
    return [*laws, SaturatingZeta()]


def _scene(outlet_width: float = 10.0, r_g: float = 0.634, nx: int = 40, ny: int = 61):
    return of.kinematic_hopper(outlet_width=outlet_width, r_g=r_g, nx=nx, ny=ny,
                               spacing=1.712 * 77 / (nx - 1))


def _numpy_solve(*args, **options):
    with kernels.forced(False):
        return of.solve(*args, **options)


def _compiled_solve(*args, **options):
    with kernels.forced(True):
        return of.solve(*args, **options)


@needs_numba
@pytest.mark.parametrize("name, options", COMPILED)
@pytest.mark.parametrize("substeps", [1, 3])
def test_compiled_step_agrees_with_the_numpy_path(name, options, substeps):
    scene = _scene()
    for law in _laws():
        scheme = of.schemes.make_scheme(name, **options)
        compiled = _compiled_solve(scene, law, scheme, substeps=substeps)
        reference = _numpy_solve(scene, law, scheme, substeps=substeps)
        assert np.abs(compiled.A - reference.A).max() <= 1e-12, law
        assert np.array_equal(compiled.valid, reference.valid)
        ours, theirs = compiled.diagnostics, reference.diagnostics
        assert ours.n_invalid == theirs.n_invalid and ours.n_stagnant == theirs.n_stagnant
        assert ours.dependent_nodes == theirs.dependent_nodes
        assert ours.non_realisable_nodes == theirs.non_realisable_nodes
        assert ours.failed_rows == theirs.failed_rows
        assert ours.realisability.n_failing == theirs.realisability.n_failing
        assert ours.realisability.min_eigenvalue == pytest.approx(
            theirs.realisability.min_eigenvalue, abs=1e-12)


@needs_numba
def test_compiled_failure_policy_matches_the_numpy_path():
    from test_schemes import _advection_scene

    scene = _advection_scene()
    with pytest.raises(of.SolverError) as compiled_error:
        _compiled_solve(scene, of.Nadler(), "explicit", on_failure="raise")
    with pytest.raises(of.SolverError) as numpy_error:
        _numpy_solve(scene, of.Nadler(), "explicit", on_failure="raise")
    assert str(compiled_error.value) == str(numpy_error.value)
    compiled = _compiled_solve(scene, of.Nadler(), "explicit", on_failure="mask")
    reference = _numpy_solve(scene, of.Nadler(), "explicit", on_failure="mask")
    assert np.array_equal(compiled.valid, reference.valid)
    assert compiled.diagnostics.failed_rows == reference.diagnostics.failed_rows
    assert compiled.diagnostics.diverged_nodes == reference.diagnostics.diverged_nodes
    assert np.abs(compiled.A - reference.A).max() <= 1e-12


def _assert_identical(batched, separate):
    assert batched.A.tobytes() == separate.A.tobytes()
    assert np.array_equal(batched.valid, separate.valid)
    ours, theirs = batched.diagnostics, separate.diagnostics
    assert ours.realisability.min_eigenvalue == theirs.realisability.min_eigenvalue
    assert ours.n_invalid == theirs.n_invalid and ours.failed_rows == theirs.failed_rows


@pytest.mark.parametrize("use_kernels", [True, False])
@pytest.mark.parametrize("name, options", [*COMPILED, ("crank_nicolson_linear", {"x_order": 4})])
def test_a_batched_march_is_bit_identical_to_separate_solves(use_kernels, name, options):
    # A fit evaluation: one law on scenes of different grains and outlets (r_g differs) ...
    scenes = [_scene(10.0, 0.634), _scene(15.0, -0.475), _scene(12.0, 0.3)]
    lz = of.LinearZeta()
    problems = [(scene, lz) for scene in scenes]
    # ... and a CMA generation: many laws on one scene, plus a per-problem option.
    problems += [(scenes[0], law) for law in _laws()]
    problems += [(scenes[1], of.Nadler(), {"v_min": 0.05})]
    with kernels.forced(use_kernels):
        scheme = of.schemes.make_scheme(name, **options)
        batched = solve_batch(problems, scheme)
        separate = [of.solve(p[0], p[1], scheme, **(p[2] if len(p) > 2 else {}))
                    for p in problems]
    for ours, theirs in zip(batched, separate, strict=True):
        _assert_identical(ours, theirs)


def test_a_failing_problem_does_not_stop_the_batch():
    from test_schemes import _advection_scene

    problems = [(_scene(), of.Nadler()), (_advection_scene(), of.Nadler()),
                (_scene(), of.LinearZeta())]
    with kernels.forced(True):
        outcomes = solve_batch(problems, "explicit", on_failure="raise")
        assert isinstance(outcomes[1], of.SolverError)
        for index in (0, 2):
            _assert_identical(outcomes[index], of.solve(*problems[index], "explicit"))


def test_the_auto_mode_compiles_only_marches_that_repay_it(monkeypatch):
    monkeypatch.setattr(kernels, "_override", None)
    monkeypatch.setenv(kernels.MODE_VARIABLE, "auto")
    monkeypatch.delenv(kernels.DISABLE_VARIABLE, raising=False)
    monkeypatch.setattr(kernels, "loaded", lambda: False)  # a process without numba yet
    assert not kernels.wanted(78 * 119)
    assert kernels.wanted(78 * 119, requested=True) == kernels.enabled()
    assert kernels.wanted(kernels.AUTO_MIN_WORK) == kernels.enabled()
    monkeypatch.setenv(kernels.MODE_VARIABLE, "never")
    assert not kernels.wanted(10**9, requested=True)
    monkeypatch.setenv(kernels.MODE_VARIABLE, "sometimes")
    with pytest.raises(ValueError, match="ORIENTFLOW_NUMBA"):
        kernels.mode()


def test_with_numba_disabled_everything_runs_on_the_numpy_path(tmp_path):
    script = textwrap.dedent("""
        import sys
        import numpy as np
        import orientflow as of
        from orientflow.schemes import kernels
        from orientflow.schemes.march import solve_batch
        assert not kernels.enabled()
        scene = of.kinematic_hopper(nx=20, ny=25, spacing=6.9)
        for name in of.SCHEMES:
            if name != "implicit_fsolve":
                assert of.SCHEMES[name]().compiled_step() is None, name
                of.solve(scene, of.LinearZeta(), name, on_failure="mask")
        outcomes = solve_batch([(scene, of.Nadler()), (scene, of.LinearZeta())], "explicit",
                               on_failure="mask",
                               compiled=True)
        assert all(isinstance(o, of.Solution) for o in outcomes)
        assert "numba" not in sys.modules, "numba was imported although disabled"
        print("ok")
    """)
    environment = {**os.environ, kernels.DISABLE_VARIABLE: "1"}
    done = subprocess.run([sys.executable, "-c", script], env=environment, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


@needs_numba
def test_compiled_realisability_check_agrees_with_the_numpy_check(random_A):
    from orientflow.schemes.spaces import PlanarSpace
    from orientflow.tensors import check_realisable

    rng = np.random.default_rng(4)
    A = random_A(rng, (500,))
    A[..., 0, 2] = A[..., 2, 0] = A[..., 1, 2] = A[..., 2, 1] = 0.0
    A[:50] += rng.normal(scale=0.3, size=(50, 3, 3)) * np.array([[1, 1, 0], [1, 1, 0],
                                                                  [0, 0, 1]])
    A[:50] = 0.5 * (A[:50] + np.swapaxes(A[:50], -1, -2))
    A[7, 0, 0] = np.nan
    states = PlanarSpace().pack(A)
    from orientflow.schemes.kernels.shared import planar_realisability

    failing, trace_error, smallest, largest = planar_realisability(
        states, np.ones(len(states), dtype=bool), 1e-8)
    reference = check_realisable(PlanarSpace().unpack(states))
    assert np.array_equal(failing, reference.failing)
    assert trace_error == pytest.approx(reference.max_trace_error, abs=1e-15)
    assert smallest == pytest.approx(reference.min_eigenvalue, abs=1e-15)
    assert largest == pytest.approx(reference.max_eigenvalue, abs=1e-15)


def test_a_fit_evaluation_batch_equals_one_evaluation_at_a_time():
    from orientflow.fitting.objective import FitObjective
    from orientflow.fitting.window import fitting_scene

    options = of.SolveOptions(on_failure="raise", check=True)
    scenes = [of.load_scene("rice_10mm"), of.load_scene("lentil_10mm")]
    prepared = [fitting_scene(scene, options) for scene in scenes]
    law = of.LinearZeta()

    def objective():
        return FitObjective([cut for cut, _ in prepared], law, list(law.parameters),
                            objective="err", reduce="mean",
                            solve_options=[o for _, o in prepared], scheme="explicit",
                            constraints="none",
                            constraint_weight=1.0, failure_penalty=None, num_workers=1,
                            progress_interval_s=None)

    Z = law.vector()[None, :] + np.random.default_rng(2).normal(scale=0.2, size=(5, 5))
    together = objective().evaluate_batch(Z)
    one_by_one = [objective()(z) for z in Z]
    assert together.tolist() == one_by_one


def test_kernel_cache_is_keyed_on_every_kernel_source(tmp_path, monkeypatch):
    """numba revalidates a cached kernel only against its own file, so a kernel calling an
    edited helper of another kernel module must not load: the cache folder is named after a
    hash of all kernel sources, and the user's NUMBA_CACHE_DIR is its base."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    copies = []
    for source in kernels._kernel_sources():
        copies.append(tmp_path / source.name)
        copies[-1].write_bytes(source.read_bytes())
    assert any(copy.name == "shared.py" for copy in copies)
    monkeypatch.setattr(kernels, "_kernel_sources", lambda: copies)
    folder = kernels.cache_directory()
    assert os.path.dirname(folder) == str(tmp_path / "cache")
    assert os.path.basename(folder).startswith("orientflow-")
    helper = tmp_path / "shared.py"
    helper.write_bytes(helper.read_bytes() + b"\n# an edited helper\n")
    assert kernels.cache_directory() != folder


def test_numba_caches_into_the_keyed_folder():
    if not kernels.enabled():
        pytest.skip("numba is not installed")
    import numba

    assert numba.config.CACHE_DIR == kernels.cache_directory()
