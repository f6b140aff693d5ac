"""The fitting layer: fitting a law's parameters to measured scenes, and what a fit says.

* :mod:`~orientflow.fitting.driver`: :func:`~orientflow.fitting.driver.fit`, the driver.
* :mod:`~orientflow.fitting.objective`: the objective (``FitObjective``) and its worker pool.
* :mod:`~orientflow.fitting.results`: :class:`~orientflow.fitting.results.FitResult`.
* :mod:`~orientflow.fitting.uncertainty`: local uncertainty, profiles, bootstrap, model
  comparison.
* :mod:`~orientflow.fitting.executors`: where independent refits run (serial, processes, Dask).
* :mod:`~orientflow.fitting.inlet`: the inlets' out-of-plane fraction, a per-scene nuisance.
* :mod:`~orientflow.fitting.thesis`: the thesis's Chapter 4 tables in one call.
* :mod:`~orientflow.fitting.homogeneous_start`: the thesis's start, linear-zeta fitted to
  homogeneous steady states.

It imports the numerics layer and :mod:`orientflow.optimizers`, never the experiment or
interfaces layers, nor the package facade ``orientflow``.
"""
