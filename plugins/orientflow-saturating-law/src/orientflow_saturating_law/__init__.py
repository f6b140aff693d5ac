"""An example orientflow plugin: the :class:`SaturatingZeta` parameter law.

Installing this package makes ``orientflow law=saturating_zeta`` work: the law class lives
here, its YAML in ``orientflow_saturating_law/conf/law/``, and a Hydra search-path plugin in
``hydra_plugins/orientflow_saturating_law/`` adds that config directory to orientflow's.
"""

from orientflow_saturating_law.law import SaturatingZeta

__all__ = ["SaturatingZeta"]
