"""Every override is checked before work starts and refused with one sentence (issue 24's
hostile overrides), hints point at what the app takes (issue 27), a plugin law's call has a
time limit, and every command ends quietly on Ctrl-C and on a closed pipe.

The configs are composed and run in this process (no `orientflow` subprocess, except one
for the closed pipe): a refused config fails before any scene is loaded, so each case costs
milliseconds.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import orientflow
from orientflow import artifacts, lifetime
from orientflow.app import RunFailed, check_override_keys, claim_directory, compose_config, run
from orientflow.errors import ConfigError
from orientflow.fitting.executors import make_executor

TESTS = Path(__file__).resolve().parent

# override(s) -> the sentence the user reads (a regular expression)
REFUSED_ON_COMPOSING = {
    "inlet.fraction=abc": r"inlet.fraction must be 'fit', 'keep' or a number in \[0, 1\], "
                          r"got 'abc'",
    "inlet.fraction=2": r"inlet.fraction must be .* got 2$",
    "inlet.fraction=nan": r"inlet.fraction must be .* got nan",
    "inlet.fraction=[1]": r"inlet.fraction must be .* got \[1\]",
    "inlet.objective=foo": r"inlet.objective must be one of \['e_a', 'err'\], got 'foo'",
    "score.representation=Z": r"score.representation must be one of \['T', 'Q'\], got 'Z'",
    "solve.substeps=100000000": r"solve.substeps must be <= 1024, got 100000000",
    "solve.v_min=${oc.env:ORIENTFLOW_SURELY_UNSET}":
        r"solve.v_min cannot be resolved: .*ORIENTFLOW_SURELY_UNSET",
    "solve.v_min=${solve.v_min}": r"solve.v_min cannot be resolved: Recursive interpolation",
    "+inlet.fractoin=0.5": r"inlet.fractoin is not an option; inlet takes fraction, objective",
    "+score.represention=Q": r"score.represention is not an option; score takes representation",
    "law.lam_a=0.5": r"law=nadler has no key 'lam_a'; it takes no keys; lam_a is a key of "
                     r"law=flow_type, law=linear_zeta",
    "scheme=implicit scheme.x_order=2": r"scheme=implicit has no key 'x_order'; its keys are "
                                        r"tol, max_iterations; x_order is a key of .*"
                                        r"scheme=implicit_linear",
}
REFUSED_BEFORE_WORK = {
    "gradient=gaussian gradient.sigma_nodes=-1": r"gradient .*Gaussian: gradient sigma_nodes "
                                                 r"must be >= 0, got -1",
    "gradient=gaussian gradient.sigma_nodes=1e6": r"gradient.sigma_nodes must be at most 100 "
                                                  r"grid nodes",
    "gradient=savitzky_golay gradient.window=2": r"gradient window must be an odd integer",
    "optimizer=cma optimizer.seed=-1": r"optimizer.seed must be an integer in \[0, 4294967295\]",
    "law._target_=orientflow.laws.base.Law": r"law._target_ orientflow.laws.base.Law is "
                                             r"abstract .* e.g. orientflow.laws.Nadler",
    "~scene": r"scene is not set \(was it removed with ~scene\?\)",
    "scene=synthetic_hopper scene.generator.nx=-3": r"scene.generator.nx must be an integer >= 3",
    "scene=synthetic_hopper scene.generator.B=abc": r"scene.generator.B must be a finite number",
    "scene=synthetic_hopper +scene.generator.width=-1": r"scene.generator.width must be > 0",
    "scene=synthetic_hopper scene.generator.nx=100000 scene.generator.ny=100000":
        r"grid of 100000 x 100000 nodes is more than the 4000000",
}


@pytest.mark.parametrize("overrides", list(REFUSED_ON_COMPOSING))
def test_a_bad_value_or_key_is_refused_on_composing(overrides):
    with pytest.raises(ConfigError, match=REFUSED_ON_COMPOSING[overrides]) as raised:
        compose_config(overrides.split())
    assert "\n" not in str(raised.value)


@pytest.mark.parametrize("overrides", list(REFUSED_BEFORE_WORK))
def test_a_bad_object_is_refused_before_any_work(overrides, tmp_path):
    cfg, choices = compose_config(overrides.split())
    with pytest.raises(RunFailed, match=REFUSED_BEFORE_WORK[overrides]) as raised:
        run(cfg, tmp_path, choices)
    assert "\n" not in str(raised.value)
    summary = artifacts.read_summary(tmp_path / artifacts.RESULT_NAME)
    assert summary["attrs"]["status"] == "failed" and summary["scenes"] == []
    assert "load_s" not in summary["attrs"].get("timings", {})  # nothing was loaded


def test_a_key_of_the_chosen_option_passes_the_hint_check():
    check_override_keys(["law=linear_zeta", "law.lam_a=0.5"])
    check_override_keys(["+experiment=thesis", "law.lam_a=0.5"])  # the preset's law
    check_override_keys(["-m", "law=linear_zeta,flow_type", "law.lam_a=0.1,0.5"])
    with pytest.raises(ConfigError, match="law=nadler has no key 'lam_a'"):
        check_override_keys(["-m", "law=linear_zeta,nadler", "law.lam_a=0.1,0.5"])
    # least_squares_global takes least_squares' keys through its defaults list.
    check_override_keys(["+experiment=thesis", "optimizer.budget=5"])
    check_override_keys(["optimizer=least_squares_global", "optimizer.explore=4"])
    with pytest.raises(ConfigError, match="has no key 'budgt'; its keys are budget"):
        check_override_keys(["optimizer=least_squares_global", "optimizer.budgt=5"])


def test_run_directories_that_are_not_a_runs_own_are_refused(tmp_path):
    for system in ("/", "/etc", "/usr/local/runs", str(Path.home())):
        with pytest.raises(ConfigError, match="is a system directory"):
            claim_directory(system)
    crowded = tmp_path / "crowded"
    crowded.mkdir()
    (crowded / "thesis.tex").write_text("keep me")
    with pytest.raises(ConfigError, match=r"is not empty \(it holds 'thesis.tex'\)"):
        claim_directory(crowded)
    assert sorted(p.name for p in crowded.iterdir()) == ["thesis.tex"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert claim_directory(empty) == empty and claim_directory(tmp_path / "new").is_dir()


def test_the_current_directory_is_not_a_run_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # empty, so only the current-directory rule can refuse it
    for directory in ("", " ", ".", str(tmp_path)):
        with pytest.raises(ConfigError, match="is the current directory"):
            claim_directory(directory)
    assert not any(tmp_path.iterdir())


def _renamed_npz(path: Path) -> Path:
    x, y = 1.5 * np.arange(8), 1.5 * np.arange(10)
    X, Y = np.meshgrid(x - x.mean(), y)
    v = 5.0 + 3.0 * np.exp(-(X / 4.0) ** 2)
    np.savez(path, x=x, y=y, vel_x=-0.02 * X * Y, v=v, Q11=0.3 * np.cos(X / 3.0) - 0.1,
             Q12=0.1 * np.sin(X / 3.0 + Y / 7.0), r_g=0.634, convention="long_axis")
    return path


def test_a_file_of_other_variable_names_is_read_with_scene_mapping(tmp_path):
    path = _renamed_npz(tmp_path / "piv.npz")
    cfg, choices = compose_config(["scene=file", f"scene.names=[{path}]", "inlet.fraction=keep"])
    with pytest.raises(RunFailed, match=r"variable 'u' \(u\) is missing; .* map names with "
                                        r"scene.mapping.u=<variable name>$"):
        run(cfg, tmp_path / "without", choices)
    cfg, choices = compose_config(["scene=file", f"scene.names=[{path}]", "inlet.fraction=keep",
                                   "scene.mapping.u=vel_x", "output=minimal"])
    summary = artifacts.read_summary(run(cfg, tmp_path / "with", choices))
    assert summary["attrs"]["status"] == "completed" and len(summary["scenes"]) == 1
    cfg, choices = compose_config(["scene=file", f"scene.names=[{path}]",
                                   "+scene.mapping.speed=s"])
    with pytest.raises(RunFailed, match="scene.mapping.speed is not an orientflow variable"):
        run(cfg, tmp_path / "unknown", choices)


# -- a plugin law that does not return ------------------------------------------------------
@pytest.fixture
def sleeping_law(monkeypatch):
    monkeypatch.setenv(lifetime.LAW_TIME_LIMIT_VARIABLE, "0.2")
    monkeypatch.setenv("ORIENTFLOW_TEST_SLEEP_S", "30")
    monkeypatch.syspath_prepend(str(TESTS))
    import sleepers

    return sleepers.SleepingLaw


def _solve_small(law):
    scene = orientflow.kinematic_hopper(nx=8, ny=12, window=None)
    return orientflow.solve(scene, law, exact_gradient=True, on_failure="mask")


def test_a_plugin_law_that_does_not_return_fails_naming_the_law(sleeping_law):
    with pytest.raises(lifetime.LawTimeLimit, match=r"law SleepingLaw did not return within "
                                                    r"0.2 s \(set ORIENTFLOW_LAW_TIME_LIMIT_S"):
        _solve_small(sleeping_law())


def test_the_time_limit_acts_in_a_worker_process(sleeping_law):
    with make_executor("processes", 2) as executor, pytest.raises(
            lifetime.LawTimeLimit, match="law SleepingLaw did not return"):
        executor.map(_solve_small, [sleeping_law(), sleeping_law()])


def test_the_time_limit_leaves_no_alarm_behind():
    with lifetime.time_limit(5.0, "law X"):
        pass
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0
    assert signal.getsignal(signal.SIGALRM) == signal.SIG_DFL


# -- Ctrl-C and closed pipes in every command ------------------------------------------------
def test_ctrl_c_in_a_command_exits_130_with_one_line(capsys):
    @lifetime.command("orientflow-example")
    def interrupted() -> int:
        raise KeyboardInterrupt

    with pytest.raises(SystemExit) as raised:
        interrupted()
    assert raised.value.code == 130
    assert capsys.readouterr().err == "orientflow-example: interrupted by the user (Ctrl-C)\n"


@pytest.mark.parametrize("module", ["orientflow.app", "orientflow.compare",
                                    "orientflow.scenes.listing", "orientflow.law_template",
                                    "orientflow.imaging.measure"])
def test_every_command_is_wrapped(module):
    main = __import__(module, fromlist=["main"]).main
    assert main.__wrapped__ is not None  # lifetime.command's functools.wraps


def test_a_listing_piped_into_head_prints_no_traceback():
    """`orientflow-scenes list | head -1`: the reader stops after one line."""
    import fcntl

    read_end, write_end = os.pipe()
    # A pipe of one page (Linux's F_SETPIPE_SZ), smaller than the listing (~12 kB), so the
    # command is still writing when the reader goes, whatever the timing.
    fcntl.fcntl(read_end, getattr(fcntl, "F_SETPIPE_SZ", 1031), 4096)
    listing = subprocess.Popen([sys.executable, "-m", "orientflow.scenes.listing", "list"],
                               stdout=write_end, stderr=subprocess.PIPE)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as reader:
        assert reader.readline().startswith(b"Packaged scenes")
    _, error = listing.communicate(timeout=60)
    assert listing.returncode == 1 and error.decode() == "", error.decode()


def test_an_inlet_fraction_estimated_at_its_bound_is_a_warning(monkeypatch, caplog):
    from orientflow.fitting import inlet

    scene = orientflow.load_scene("rice_10mm")
    for fraction, warned in ((1.0, True), (0.4, False)):
        monkeypatch.setattr(inlet, "estimate_fraction", lambda *a, f=fraction, **k:
                            inlet.FractionEstimate(fraction=f, value=0.1, n_solves=3,
                                                   objective="e_a", representation="T"))
        caplog.clear()
        with caplog.at_level("WARNING", logger="orientflow.fitting.inlet"):
            inlet.prepare_inlets([scene], orientflow.laws.Nadler(), {}, "fit")
        assert ("estimated at its upper bound 1 for Nadler" in caplog.text) is warned
