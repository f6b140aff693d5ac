"""orientflow-compare: rows per scene and run, statuses, sorting, filtering, formats."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import orientflow
from orientflow import artifacts, compare
from orientflow.artifacts import RunRecord
from orientflow.experiment.run import SceneRecord
from orientflow.fitting.results import FitResult
from orientflow.projections import project_2d, traceless_form
from orientflow.runs import read


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("outputs")
    scene = orientflow.kinematic_hopper(nx=30, ny=40, spacing=4.4, name="hopper_a")
    truth = orientflow.solve(scene, orientflow.Nadler(), "implicit", on_failure="mask")
    scene = dataclasses.replace(scene, measurement=traceless_form(project_2d(truth.A)))
    unmeasured = orientflow.kinematic_hopper(nx=30, ny=40, spacing=4.4, name="hopper_b")

    def write(name, law, law_name, optimizer="none", fit=None, scenes=(scene,)):
        records = []
        for s in scenes:
            solution = orientflow.solve(s, law, "implicit", on_failure="mask")
            records.append(SceneRecord(scene=s, solution=solution,
                                       scores=orientflow.score(solution, s),
                                       timings={"solve_s": 0.5}))
        (root / name).mkdir(parents=True)
        artifacts.write_result(root / name / "result.h5", RunRecord(
            status="completed", scenes=records, law=law, fit=fit, metadata={
                "choice_law": law_name, "choice_scheme": "implicit",
                "choice_optimizer": optimizer}))

    write("d/01_nadler", orientflow.Nadler(), "nadler", scenes=(scene, unmeasured))
    fitted = orientflow.LinearZeta(lam_a=0.5)
    write("d/02_fit", fitted, "linear_zeta", "nelder_mead", FitResult(
        best_law=fitted, best_value=12.5, history={"objective": np.array([13.0, 12.5])},
        parameter_names=list(fitted.parameters), free_parameters=list(fitted.parameters),
        n_evaluations=2, n_failures=0, wall_time_s=1.0, optimizer_name="nelder_mead"))
    (root / "d/03_failed").mkdir()
    artifacts.write_result(root / "d/03_failed/result.h5", RunRecord(
        status="failed", error="law LinearZeta: parameter lam_a=99.0 is outside its bounds",
        metadata={"choice_law": "linear_zeta", "choice_scheme": "implicit",
                  "scene_label": "rice_10mm"}))
    (root / "d/04_running/.hydra").mkdir(parents=True)
    (root / "d/04_running/.hydra/hydra.yaml").write_text(
        "hydra:\n  runtime:\n    choices:\n      law: nadler\n      scene: lentil_10mm\n"
        "      scheme: heun\n      optimizer: none\n")
    (root / "d/05_junk").mkdir()
    (root / "d/05_junk/result.h5").write_bytes(b"half a file")
    return root


def test_every_run_and_scene_is_one_row(runs):
    rows = compare.sort_rows(compare.collect([runs]), "run")
    summary = [(r["run"].rsplit("/", 1)[-1], r["scene"], r["law"], r["status"]) for r in rows]
    assert summary == [
        ("01_nadler", "hopper_a", "nadler", "completed"),
        ("01_nadler", "hopper_b", "nadler", "completed"),
        ("02_fit", "hopper_a", "linear_zeta", "completed"),
        ("03_failed", "rice_10mm", "linear_zeta", "failed"),
        ("04_running", "lentil_10mm", "nadler", "incomplete"),
        ("05_junk", "", "", "unreadable"),
    ]
    nadler_a, nadler_b, fit, failed, running, junk = rows
    assert nadler_a["err"] == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(nadler_b["err"]) and nadler_b["error"].startswith("no measurement")
    assert nadler_a["solve_s"] == 0.5
    assert fit["optimizer"] == "nelder_mead"
    assert fit["parameters"].startswith("lam_a=0.5 lam_b=2.1336")
    assert fit["e_a_percent"] > 0
    assert "outside its bounds" in failed["error"]
    assert running["scheme"] == "heun" and "no result.h5" in running["error"]
    assert "cannot be read" in junk["error"]


def test_sort_puts_missing_values_last_and_filter_matches_globs(runs):
    rows = compare.collect([runs])
    by_e_a = compare.sort_rows(rows, "e_a_percent")
    assert [r["scene"] for r in by_e_a[:2]] == ["hopper_a", "hopper_a"]
    assert by_e_a[0]["law"] == "nadler"  # its own truth: E_A = 0
    assert all(math.isnan(r["e_a_percent"]) for r in by_e_a[2:])
    descending = compare.sort_rows(rows, "e_a_percent", descending=True)
    assert descending[0]["law"] == "linear_zeta" and math.isnan(descending[-1]["e_a_percent"])
    assert {r["scene"] for r in compare.filter_rows(rows, ["scene=hopper_*"])} == {
        "hopper_a", "hopper_b"}
    assert len(compare.filter_rows(rows, ["law=nadler", "status=completed"])) == 2
    with pytest.raises(ValueError, match="'colour' is not a column"):
        compare.filter_rows(rows, ["colour=red"])
    with pytest.raises(ValueError, match="COLUMN=PATTERN"):
        compare.filter_rows(rows, ["colour"])


def test_formats(runs):
    rows = compare.sort_rows(compare.filter_rows(compare.collect([runs]), ["law=nadler"]),
                             "run")
    csv_text = compare.to_csv(rows)
    assert csv_text.splitlines()[0] == ",".join(compare.COLUMNS)
    assert len(csv_text.splitlines()) == 4
    markdown = compare.to_markdown(rows).splitlines()
    assert markdown[0].startswith("| run | scene | geometry | law |")
    assert markdown[1].count("---:") == len(compare.NUMERIC) and len(markdown) == 5
    text = compare.to_text(rows).splitlines()
    assert text[0].startswith("runs under ") and text[0].split()[2].endswith("d/")
    assert text[1].split()[:4] == ["run", "scene", "geometry", "law"] and len(text) == 6
    assert text[3].split()[0] == "01_nadler"


def test_sort_and_filter_take_the_names_the_table_prints(runs):
    rows = compare.collect([runs])
    for name in ("E_A", "E_A (%)", "e_a", "e_a_percent"):
        assert compare.sort_rows(rows, name)[0]["law"] == "nadler"
    assert compare.sort_rows(rows, "Err")[0]["err"] == pytest.approx(0.0, abs=1e-9)
    assert compare.sort_rows(rows, "solve (s)")[0]["solve_s"] == 0.5
    assert len(compare.filter_rows(rows, ["fitted parameters=lam_a=0.5 *"])) == 1
    assert len(compare.filter_rows(rows, ["E_A=?*"])) == 2  # the scored rows
    with pytest.raises(ValueError, match="is not a column; choose one of: run, scene"):
        compare.sort_rows(rows, "colour")


def test_long_parameters_and_errors_are_never_cut(runs):
    text = compare.to_text(compare.collect([runs]))
    assert "lam_a=0.5 lam_b=2.1336 psi_a=-1.1723 psi_b=-1.4416 psi_c=1.3951" in text
    assert "law LinearZeta: parameter lam_a=99.0 is outside its bounds" in text


def test_run_paths_keep_the_timestamp_and_job_number():
    long = ("2026-12-14/23-39-08.151358_multirun_law=linear_zeta+lam_a=0.1,0.5/"
            "1_lentil_10mm_linear_zeta_crank_nicolson_linear_lam_a=0.5")
    assert compare.short_run(long) == "2026-12-14/23-39-08.151358_multirun/1"
    assert compare.short_run("2026-12-14/09-30-13.358798_rice_10mm_nadler_implicit") == (
        "2026-12-14/09-30-13.358798")
    assert compare.short_run("d/01_nadler") == "d/01_nadler"  # not Hydra's names: whole


def test_main_writes_outputs_and_rejects_bad_arguments(runs, tmp_path, capsys):
    csv_path, figure = tmp_path / "t.csv", tmp_path / "f.png"
    assert compare.main([str(runs), "--csv", str(csv_path), "--figure", str(figure),
                         "--status", "completed"]) == 0
    assert len(csv_path.read_text().splitlines()) == 1 + 3
    assert figure.stat().st_size > 5_000
    assert "3 completed" in capsys.readouterr().err
    assert compare.main([str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert compare.main([str(runs), "--filter", "oops"]) == 2
    assert compare.main([str(runs), "--plot", "e_a"]) == 2
    assert "METRIC:KEY" in capsys.readouterr().err
    from orientflow import report

    assert report.plot_comparison([], tmp_path / "none.png") is None


def _row(**values):
    """A completed, scored row of a synthetic scene with the given values."""
    row = read._blank_row(Path("outputs/x"))
    row.update(status="completed", scene="rice_10mm", law="nadler", scheme="implicit",
               optimizer="none", synthetic=True, e_a_percent=10.0, err=5.0, solve_s=1.0)
    row.update(values)
    row["swept"] = tuple(k for k in values if "." in k)  # as add_swept_columns would
    return row


def test_comparison_never_merges_runs_that_differ_in_more_than_the_scene(tmp_path):
    from orientflow import report

    rows = [_row(run="a/1", scheme="implicit", e_a_percent=9.0),
            _row(run="a/2", scheme="heun", e_a_percent=12.0),
            _row(run="a/3", scheme="heun", scene="lentil_10mm", e_a_percent=14.0)]
    labels = report.plot_comparison(rows, tmp_path / "c.png")
    assert labels == ["heun", "implicit"]  # one bar per scheme, not the best of both
    rows.append(_row(run="a/4", law="linear_zeta", scheme="heun"))
    assert report.plot_comparison(rows, tmp_path / "c.png") == [
        "linear_zeta, heun", "nadler, heun", "nadler, implicit"]


def test_sweep_plot_draws_one_line_per_other_key(tmp_path):
    from orientflow import report

    rows = [_row(run=f"s/{n}", scene=scene, e_a_percent=e_a, **{"law.lam_a": lam})
            for n, (scene, lam, e_a) in enumerate([
                ("rice_10mm", 0.1, 9.0), ("rice_10mm", 0.5, 8.0), ("rice_10mm", 1.0, 7.0),
                ("lentil_10mm", 0.1, 12.0), ("lentil_10mm", 0.5, 11.0)])]
    drawn = report.plot_sweep(rows, "E_A", "lam_a", tmp_path / "s.png")
    assert (drawn.metric, drawn.key, drawn.x) == ("e_a_percent", "law.lam_a", [0.1, 0.5, 1.0])
    assert drawn.series == {"rice_10mm": [(0.1, 9.0), (0.5, 8.0), (1.0, 7.0)],
                            "lentil_10mm": [(0.1, 12.0), (0.5, 11.0)]}
    assert (tmp_path / "s.png").stat().st_size > 5_000
    bars = report.plot_sweep([_row(run="b/1", scheme="heun", solve_s=2.0),
                              _row(run="b/2", scheme="implicit", solve_s=3.0)],
                             "solve_s", "scheme", tmp_path / "b.png")
    assert bars.x == ["heun", "implicit"] and bars.series == {
        "all runs": [("heun", 2.0), ("implicit", 3.0)]}
    with pytest.raises(ValueError, match="not a number column"):
        report.plot_sweep(rows, "scheme", "lam_a", tmp_path / "x.png")


def test_load_runs_gives_records_and_a_data_frame(runs):
    records = compare.load_runs(runs)
    assert len(records) == 6 and {"run", "e_a_percent", "run_path"} <= set(records[0])
    pandas = pytest.importorskip("pandas", reason="the pandas extra is not installed")
    frame = compare.load_runs([runs], as_frame=True)
    assert isinstance(frame, pandas.DataFrame) and len(frame) == 6
    assert frame["e_a_percent"].dtype == float
    assert list(frame.columns[:4]) == ["run", "scene", "geometry", "law"]


def test_html_report_is_one_self_contained_page(runs, tmp_path):
    from orientflow import report

    page = report.write_html(compare.collect([runs]), tmp_path / "r.html", paths=[runs])
    text = page.read_text()
    assert text.startswith("<!DOCTYPE html>") and "</html>" in text
    assert text.count("data:image/png;base64,") >= 1
    assert "http://" not in text and "https://" not in text  # nothing fetched
    assert "outside its bounds" in text and "hopper_a" in text


def _configured(optimizer="none", fitted=None, law="linear_zeta", **config):
    """A row as rows_of_run reads it: resolved config, overrides, the fit's free values."""
    overrides = ["law.lam_a=0.5", f"optimizer={optimizer}", "optimizer.budget=300",
                 "output=minimal" if config.pop("minimal", False) else "output=standard"]
    return _row(law=law, optimizer=optimizer, overrides=overrides, fitted=fitted or {},
                config={"law": config, "optimizer": {"budget": 300}}, swept=())


def test_columns_show_what_acted_a_fitted_value_and_nothing_for_keys_that_did_not_act():
    rows = [_configured(lam_a=0.5), _configured(lam_a=0.5, minimal=True),
            _configured("nelder_mead", fitted={"lam_a": 1.25}, lam_a=0.5),
            _configured(law="nadler")]
    keys = compare.add_swept_columns(rows)
    # optimizer.budget acted in one run only (300): no column. lam_a: the fitted run shows
    # the value it was scored with, not its start; Nadler has no lam_a.
    assert "optimizer.budget" not in keys and "law.lam_a" in keys and "output" in keys
    assert [r["law.lam_a"] for r in rows[:3]] == [0.5, 0.5, 1.25]
    assert math.isnan(rows[3]["law.lam_a"])
    # The output level is in the table, but configurations differ only in what acts.
    assert "output" not in compare.dimensions(rows)
    labels = {compare.describe(r, compare.varying_dimensions(rows, compare.dimensions(rows)))
              for r in rows}
    assert labels == {"linear_zeta, no fit, lam_a=0.5", "linear_zeta, fit: nelder_mead, "
                      "lam_a=1.25", "nadler, no fit"}
    for row in rows:
        row.update(status="failed")
    rows[0]["config"] = {}  # unreadable config: the override as written
    assert read._setting(rows[0], "optimizer.budget") == "300"


def test_html_holds_every_figure_asked_for_on_the_command(runs, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    page = tmp_path / "sweep.html"
    assert compare.main([str(runs), "--plot", "solve_s:scene", "--plot", "e_a:law",
                         "--html", str(page)]) == 0
    text = page.read_text()
    assert (tmp_path / "solve_s_vs_scene.png").exists()
    # The --plot figures, each once (e_a:law is also one the report draws of itself).
    assert text.count("<figcaption>solve (s) against scene</figcaption>") == 1
    assert text.count("<figcaption>E_A (%) against law</figcaption>") == 1
