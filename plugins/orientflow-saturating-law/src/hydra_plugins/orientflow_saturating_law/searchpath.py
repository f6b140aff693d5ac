"""Adds the plugin's configs (``law/saturating_zeta.yaml``) to orientflow's search path."""

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class OrientflowSaturatingLawSearchPath(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        search_path.append(provider="orientflow-saturating-law",
                           path="pkg://orientflow_saturating_law.conf")
