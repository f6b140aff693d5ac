"""Hydra discovers plugins in the ``hydra_plugins`` namespace package."""
