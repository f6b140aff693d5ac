"""Synthetic scenes: the generators of the packaged SYNTHETIC scenes and of analytic twins,
which solve the model for their measurement, and their truth law.

They sit on top of the numerics (they call :func:`orientflow.solve`), so
:mod:`orientflow.scenes` stays plain data and its files: ``generate`` (the packaged hopper
scenes, ``analytic_twin``, ``validation_scene``, ``GRAINS``; ``python -m
orientflow.synthetic.generate`` rewrites ``orientflow/data/*.h5``), ``generate_axisymmetric``
(the packaged silos) and ``truth`` (``SceneTruth``).
"""
