"""orientflow-compare: rows per scene and run, statuses, sorting, filtering, formats."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import orientflow
from orientflow import artifacts, compare
from orientflow.artifacts import RunRecord, SceneRecord
from orientflow.projections import project_2d, traceless_form


@dataclasses.dataclass
class FakeFit:
    best_law: orientflow.Law
    best_value: float
    history: dict
    parameter_names: list
    n_evaluations: int
    n_failures: int
    wall_time_s: float
    optimizer_name: str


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
    write("d/02_fit", fitted, "linear_zeta", "nelder_mead", FakeFit(
        best_law=fitted, best_value=12.5, history={"objective": np.array([13.0, 12.5])},
        parameter_names=list(fitted.parameters), n_evaluations=2, n_failures=0,
        wall_time_s=1.0, optimizer_name="nelder_mead"))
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
    with pytest.raises(ValueError, match="COLUMN=PATTERN"):
        compare.filter_rows(rows, ["colour=red"])


def test_formats(runs):
    rows = compare.sort_rows(compare.filter_rows(compare.collect([runs]), ["law=nadler"]),
                             "run")
    csv_text = compare.to_csv(rows)
    assert csv_text.splitlines()[0] == ",".join(compare.COLUMNS)
    assert len(csv_text.splitlines()) == 4
    markdown = compare.to_markdown(rows).splitlines()
    assert markdown[0].startswith("| run | scene | law |")
    assert markdown[1].count("---:") == 5 and len(markdown) == 5
    text = compare.to_text(rows).splitlines()
    assert text[0].split()[:3] == ["run", "scene", "law"] and len(text) == 5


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
    assert compare.plot_comparison([], tmp_path / "none.png") is False
