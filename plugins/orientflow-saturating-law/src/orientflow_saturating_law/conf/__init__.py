"""Hydra configs of the plugin (found through its search-path plugin)."""
