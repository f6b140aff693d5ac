"""One module per workflow; the config's ``workflow`` key names the module.

A workflow module defines ``run(cfg, context) -> RunOutcome``
(:class:`~orientflow.experiment.run.RunOutcome`): it loads and builds what it needs from the
config (:mod:`orientflow.experiment.build`), computes, and returns records and data; the app
writes them.  A new workflow is a new module here, selected with ``workflow=<module name>``.
"""
