"""The experiment layer: the typed config (:mod:`~orientflow.experiment.config`), building a
run's objects from it (:mod:`~orientflow.experiment.build`), running a workflow
(:mod:`~orientflow.experiment.run`) and the workflows themselves, one module each
(:mod:`orientflow.experiment.workflows`).  It imports the fitting and numerics layers, never
the interfaces (:mod:`orientflow.app`, :mod:`orientflow.figures`, :mod:`orientflow.artifacts`).
"""
