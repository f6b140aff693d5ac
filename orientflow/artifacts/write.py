"""Writing ``result.h5``: a :class:`~orientflow.artifacts.record.RunRecord` built in memory
(:func:`result_image`) and written atomically (:func:`write_result`).  The schema is in
``docs/artifacts.md``; maps and fields are written only at the output level asked for."""

from __future__ import annotations

import dataclasses
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow.artifacts import files
from orientflow.artifacts.hdf5 import MAX_ARRAY_ATTRIBUTE, dataset, set_attrs, to_json
from orientflow.artifacts.record import SCHEMA, SCHEMA_VERSION, RunRecord, environment, safe_stem
from orientflow.experiment.config import OUTPUT_LEVELS
from orientflow.projections import ordering_2d, principal_angle, project_2d
from orientflow.scenes.io import hdf5_image

if TYPE_CHECKING:
    from orientflow.experiment.run import SceneRecord
    from orientflow.fitting.results import FitResult
    from orientflow.laws.base import Law


def _law_attrs(law: Law) -> dict[str, Any]:
    lower, upper = law.bounds()
    return {"class": f"{type(law).__module__}.{type(law).__qualname__}", "repr": repr(law),
            "depends_on_A": bool(law.depends_on_A), "inputs": sorted(law.declared_inputs),
            "parameter_names": list(law.parameters),
            "lower_bounds": lower.tolist(), "upper_bounds": upper.tolist()}


def _write_scene(group: Any, record: SceneRecord, level: str) -> None:
    scene = record.scene
    set_attrs(group, {
        "name": scene.name, "geometry": scene.geometry, "r_g": scene.r_g,
        "shape": list(scene.shape),
        "spacing_mm": [scene.dx, scene.dy],
        "window": list(scene.window) if scene.window is not None else "null",
        "has_measurement": scene.measurement is not None,
        "solved": record.solution is not None, "scored": record.scores is not None,
        "synthetic": bool(scene.provenance.get("synthetic", False)),
    })
    provenance = group.create_group("provenance")
    set_attrs(provenance, scene.provenance)
    provenance.attrs["json"] = to_json(scene.provenance)
    if scene.grain:
        set_attrs(group.create_group("grain"), scene.grain)
    set_attrs(group.create_group("timings"), record.timings)
    if record.solution is None:
        return
    solution = record.solution
    diagnostics = group.create_group("diagnostics")
    set_attrs(diagnostics, solution.diagnostics.scalars())
    set_attrs(diagnostics, {f"law_{k}": v for k, v in record.law_range.items()})
    failed_rows = np.asarray(solution.diagnostics.failed_rows, dtype=int)
    # A numeric attribute must fit one 64 kB object-header message; a longer list is JSON
    # text (a string lives in the heap), which read_summary gives back as the same list.
    diagnostics.attrs["failed_rows"] = (failed_rows if failed_rows.size <= MAX_ARRAY_ATTRIBUTE
                                        else to_json(failed_rows))
    if record.scores is not None:
        set_attrs(group.create_group("scores"), record.scores.scalars())
    if level == "scalars":
        return
    maps = group.create_group("maps")
    T_model = project_2d(solution.A)
    dataset(maps, "theta_model", principal_angle(T_model), "rad",
             "axial principal angle of the model's 2D tensor (eq. 4.1, 4.3)")
    dataset(maps, "zeta_model", ordering_2d(T_model), "1", "2D eigenvalue gap of the model")
    dataset(maps, "valid", solution.valid, "", "node solved and trusted")
    if record.scores is not None:
        scores = record.scores
        dataset(maps, "theta_measured", scores.theta_measured, "rad",
                 "axial principal angle of the measurement (symmetry-axis convention)")
        dataset(maps, "zeta_measured", scores.zeta_measured, "1",
                 "2D eigenvalue gap of the measurement")
        dataset(maps, "err_map", scores.err_map, "1",
                 "|d_theta|/(2 pi) + |d_zeta| per scored node, NaN elsewhere")
        dataset(maps, "e_a_map", scores.e_a_map, "1",
                 "|T_exp - T_model|_F / |T_exp|_F per scored node, NaN elsewhere")
        dataset(maps, "scored", scores.scored, "", "node entered the scores")
    if level == "fields":
        fields = group.create_group("fields")
        dataset(fields, "A", solution.A, "1", "orientation tensors (ny, nx, 3, 3)")
        dataset(fields, "valid", solution.valid)
        dataset(fields, "stagnant", solution.stagnant)
        dataset(fields, "x", scene.x, "mm")
        dataset(fields, "y", scene.y, "mm")
        dataset(fields, "u", scene.u, "mm/s")
        dataset(fields, "v", scene.v, "mm/s")
        if scene.measurement is not None:
            dataset(fields, "measurement", scene.measurement, "1",
                     "measured traceless 2D tensors Q as stored in the scene")


def _write_fit(group: Any, fit: FitResult) -> None:
    """Every scalar field of a ``FitResult`` as an attribute (lists and dicts as JSON), the
    best law's parameters in ``best_parameters`` and the history as datasets."""
    scalars: dict[str, Any] = {f.name: getattr(fit, f.name) for f in dataclasses.fields(fit)}
    scalars.update(best_value=fit.best_value, n_evaluations=fit.n_evaluations,
                   n_failures=fit.n_failures, wall_time_s=fit.wall_time_s,
                   parameter_names=list(fit.parameter_names),
                   optimizer_name=getattr(fit, "optimizer_name", ""))
    set_attrs(group, {k: v for k, v in scalars.items()
                       if k not in ("best_law", "history", "uncertainty", "profiles",
                                    "bootstrap")})
    group.attrs["best_law"] = repr(fit.best_law)
    set_attrs(group.create_group("best_parameters"), fit.best_law.values)
    history = group.create_group("history")
    for name, values in fit.history.items():
        dataset(history, name, np.asarray(values))
    _write_fit_checks(group, fit)


def _write_fit_checks(group: Any, fit_result: FitResult) -> None:
    """``/fit/uncertainty`` (local), ``/fit/profiles/<parameter>``, ``/fit/bootstrap``."""
    u = fit_result.uncertainty
    if u is not None:
        node = group.create_group("uncertainty")
        set_attrs(node, u.scalars())
        for name, values in u.arrays().items():
            dataset(node, name, np.asarray(values, dtype=float))
    if fit_result.profiles:
        node = group.create_group("profiles")
        for prof in fit_result.profiles:
            sub = node.create_group(prof.parameter)
            set_attrs(sub, {"best_value": prof.best_value, "threshold": prof.threshold,
                             "interval": list(prof.interval), "level": prof.level,
                             "n_evaluations": prof.n_evaluations,
                             "wall_time_s": prof.wall_time_s, "quantity": prof.quantity,
                             "noise_variance": prof.noise_variance,
                             "inflation": prof.inflation})
            for name in ("values", "objective", "others"):
                dataset(sub, name, getattr(prof, name))
    boot = fit_result.bootstrap
    if boot is not None:
        node = group.create_group("bootstrap")
        set_attrs(node, {"parameter_names": boot.parameter_names, "sigma": boot.sigma,
                          "seed": boot.seed, "level": boot.level,
                          "n_replicates": int(len(boot.estimates)),
                          "n_evaluations": boot.n_evaluations,
                          "wall_time_s": boot.wall_time_s, "executor": boot.executor})
        for name, values in (("generating", boot.generating), ("estimates", boot.estimates),
                             ("objective", boot.objective),
                             ("standard_errors", boot.standard_errors), ("mean", boot.mean),
                             ("sd", boot.sd), ("percentile_interval",
                                               boot.percentile_interval),
                             ("coverage", boot.coverage)):
            dataset(node, name, np.asarray(values, dtype=float))


def result_image(record: RunRecord) -> bytes:
    """The bytes of the ``result.h5`` of ``record``, built in memory
    (:func:`orientflow.scenes.io.hdf5_image`: a full disk never reaches HDF5)."""
    if record.output_level not in OUTPUT_LEVELS:
        raise ValueError(f"output level must be one of {OUTPUT_LEVELS}, "
                         f"got {record.output_level!r}")
    return hdf5_image(lambda h5: _fill_result(h5, record))


def _fill_result(h5: Any, record: RunRecord) -> None:
    set_attrs(h5, {
        "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "status": record.status,
        "error": record.error, "error_type": record.error_type,
        "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "output_level": record.output_level, "config_yaml": record.config_yaml,
        "argv": list(sys.argv), "plots": record.plots, "warnings": record.warnings,
        "scene_names": [r.scene.name for r in record.scenes],
    })
    if "git_commit" not in record.metadata:  # a run's record has the environment it began in
        set_attrs(h5, environment())
    set_attrs(h5, record.metadata)
    set_attrs(h5.create_group("timings"), record.timings)
    if record.law is not None:
        law = h5.create_group("law")
        set_attrs(law, _law_attrs(record.law))
        set_attrs(law.create_group("parameters"), record.law.values)
    scenes = h5.create_group("scenes")
    for index, scene_record in enumerate(record.scenes):
        # "/" would nest groups; the exact name is the group's "name" attribute.
        key = f"{index:02d}_{safe_stem(scene_record.scene.name)}"
        group = scenes.create_group(key)
        _write_scene(group, scene_record, record.output_level)
    if record.fit is not None:
        _write_fit(h5.create_group("fit"), record.fit)


def write_result(path: str | Path, record: RunRecord) -> Path:
    """Write ``record`` to ``path`` atomically and return the path.

    The file is built in memory (:func:`result_image`), written under a temporary name in
    the same directory and renamed over ``path`` only when complete, so a crash or a full
    disk never leaves a file that looks finished.

    Args:
        path: the result file (conventionally ``<run dir>/result.h5``).
        record: what to write; ``record.output_level`` decides whether maps and fields go in.

    Raises:
        ResultWriteError: the file could not be written (the message names path and cause).
    """
    path = Path(path)
    image = result_image(record)
    try:
        files.remove_partial_files(path)
    except OSError:  # a read-only directory: the write below says so
        pass
    return files.write_bytes_atomically(path, image)

