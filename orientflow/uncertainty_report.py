"""The ``uncertainty.md`` of a fit: its local uncertainty, the profiles and the parametric
bootstrap of the global checks (when they ran), and its model-comparison entry, as
Markdown.  A workflow returns an :class:`~orientflow.experiment.requests.UncertaintyReport`; the
app formats it here and writes the file."""

from __future__ import annotations

from orientflow.experiment.requests import UncertaintyReport
from orientflow.fitting.uncertainty.models import (
    MODEL_NOTE,
    model_entry,
    model_rows,
    models_markdown,
)


def uncertainty_markdown(report: UncertaintyReport) -> str:
    """The Markdown text of ``report`` (title, local uncertainty with its warnings,
    profiles, bootstrap, model-comparison entry)."""
    fit_result = report.fit
    u = fit_result.uncertainty
    parts = [f"# Uncertainty of the fit of {report.label}\n"]
    if u is not None and u.ok:
        parts += [f"Local ({u.objective}; {u.n_nodes} nodes, {u.n_residuals} residuals, "
                  f"{u.n_effective:.0f} effective; correlation bandwidth {u.bandwidth_nodes} "
                  f"nodes; {u.n_evaluations} law evaluations, {u.wall_time_s:.1f} s):\n",
                  u.table_markdown(), "Singular directions (strongest first):\n",
                  *[f"- {line}" for line in u.direction_names()], ""]
        parts += [f"**{w}**\n" for w in u.warnings()]
    if fit_result.profiles:
        parts += ["## Profiles\n", "| parameter | profile interval | threshold | "
                  "evaluations | wall s |", "|---|---|---|---|---|"]
        parts += [f"| {p.parameter} | [{p.interval[0]:.4g}, {p.interval[1]:.4g}] | "
                  f"{p.threshold:.3g} | {p.n_evaluations} | {p.wall_time_s:.1f} |"
                  for p in fit_result.profiles] + [""]
    boot = fit_result.bootstrap
    if boot is not None:
        parts += [f"## Parametric bootstrap ({report.replicates} replicates, seed "
                  f"{boot.seed}, noise sd {', '.join(f'{s:.3g}' for s in boot.sigma)}"
                  f"; {boot.n_evaluations} evaluations, {boot.wall_time_s:.0f} s on "
                  f"{boot.executor})\n", boot.table_markdown(u)]
    if u is not None:
        parts += ["## Model comparison entry\n", models_markdown(model_rows(
            [model_entry(fit_result)])), MODEL_NOTE, ""]
    return "\n".join(parts) + "\n"
