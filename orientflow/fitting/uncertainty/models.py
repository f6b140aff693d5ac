"""Model comparison: laws fitted to the same scenes, compared by an information criterion
on their residuals (:func:`model_rows`, :func:`models_markdown`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from orientflow.fitting.results import FitResult


MODEL_COLUMNS = ("law", "scenes", "objective", "value", "n_free", "rank", "n_residuals",
                 "n_effective", "log_likelihood", "aic", "bic", "delta_aic", "delta_bic")


def model_rows(entries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of the model comparison from ``{"law", "scenes", "objective", "value",
    "n_free", **LocalUncertainty.scalars()}`` dicts; ``delta_aic``/``delta_bic`` against
    the best law among those fitted to the same scenes with the same objective."""
    rows = []
    for entry in entries:
        row = {key: entry.get(key, math.nan) for key in MODEL_COLUMNS}
        row["_raw"] = entry.get("log_likelihood_independent", math.nan)
        rows.append(row)
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["scenes"], row["objective"]), []).append(row)
    for group in groups.values():
        # One effective sample for the whole group (its most correlated member's), so that
        # every law is judged on the same footing.
        ratios = [r["n_effective"] / r["n_residuals"] for r in group
                  if np.isfinite(r["n_effective"]) and r["n_residuals"] > 0]
        ratio = min(ratios) if ratios else math.nan
        for r in group:
            k = r["rank"] + 2
            r["n_effective"] = ratio * r["n_residuals"]
            r["log_likelihood"] = ratio * r.pop("_raw")
            r["aic"] = -2.0 * r["log_likelihood"] + 2.0 * k
            r["bic"] = -2.0 * r["log_likelihood"] + k * math.log(r["n_effective"])
        for criterion in ("aic", "bic"):
            known = [r[criterion] for r in group if np.isfinite(r[criterion])]
            best = min(known) if known else math.nan
            for r in group:
                r[f"delta_{criterion}"] = r[criterion] - best
    return sorted(rows, key=lambda r: (r["scenes"], r["objective"], r["aic"]))


def model_entry(fit_result: FitResult) -> dict[str, Any]:
    """The model-comparison entry of a :class:`~orientflow.fitting.FitResult`."""
    u = fit_result.uncertainty
    # A local uncertainty that could not be computed has no residual statistics to compare.
    return {**(u.scalars() if u is not None and u.ok else {}),
            "law": fit_result.best_law.name, "scenes": ",".join(fit_result.scene_names),
            "objective": f"{fit_result.reduce} {fit_result.objective}",
            "value": fit_result.best_value, "n_free": len(fit_result.free_parameters)}


def models_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The model-comparison table as Markdown (numbers to 4 significant digits)."""
    head = ("| law | scenes | objective | value | free | determined | residuals | "
            "effective | log-lik. | AIC | BIC | dAIC | dBIC |")
    lines = [head, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def cell(value: Any) -> str:
        if isinstance(value, float):
            return "" if not np.isfinite(value) else f"{value:.4g}"
        return str(value)

    for row in rows:
        lines.append("| " + " | ".join(cell(row[c]) for c in MODEL_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


MODEL_NOTE = (
    "Log-likelihood: Gaussian residuals with one maximum-likelihood variance per residual "
    "kind, at the fitted parameters (which minimise the objective, not the squared "
    "residuals), multiplied by n_effective / n_residuals because neighbouring nodes are "
    "correlated (n_effective divides the residual count by the variance inflation of their "
    "spatial correlation, summed with a Bartlett kernel over the estimated bandwidth). "
    "AIC = -2 logL + 2 k, BIC = -2 logL + k ln(n_effective), k = determined combinations + "
    "2 variances; flat directions cost nothing because they fit nothing.  Rows of the same "
    "scenes and objective share one effective sample (the smallest n_effective / n_residuals "
    "among them); compare only within such a group.  dAIC > 10 is strong evidence against a "
    "law; with model error far above the noise (lift, closure) prefer the bootstrap and "
    "held-out scenes to any criterion.")

