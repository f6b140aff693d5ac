"""The run table: many runs as rows, their columns, their formatting and what tells them
apart.  ``orientflow-compare`` (:mod:`orientflow.compare`), the cross-run figures
(:mod:`orientflow.figures.runs`) and the HTML report (:mod:`orientflow.report`) all read runs
through it, and none of it imports them.

* :mod:`~orientflow.runs.columns`: the columns, headers, numeric columns; naming, filtering
  and sorting by a column;
* :mod:`~orientflow.runs.read`: run directories into rows (:func:`load_runs` for Python);
* :mod:`~orientflow.runs.tables`: text, Markdown and CSV tables;
* :mod:`~orientflow.runs.dimensions`: the dimensions of a set of runs and their labels.

Modules of orientflow import the submodules; this package re-exports :func:`load_runs` for
users.
"""

from orientflow.runs.read import load_runs

__all__ = ["load_runs"]
