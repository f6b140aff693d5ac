"""The Hydra config tree of the orientflow app, installed as the package ``orientflow.conf``.

Only YAML lives here; this file makes the directory an importable package so that Hydra can
find it as ``pkg://orientflow.conf`` in an installed (non-editable) orientflow too.
"""
