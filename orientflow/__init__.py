"""orientflow: continuum models of grain orientation in steady hopper flows.

Data flows one way: scene -> kinematics -> scheme(law) -> solution -> scores -> artifacts.
The code is in four layers, each importing only its own and those below it
(``tests/test_layers.py`` checks it): numerics (tensors, projections, gradients, kinematics,
laws, schemes, scenes, scores, reference, homogeneous), fitting (``orientflow.optimizers``,
``orientflow.fitting``), experiment (``orientflow.experiment``: config, building, workflows)
and interfaces (``orientflow.app``, ``compare``, ``artifacts``, ``figures``, ``report``,
``naming``, ``law_template``).  This facade re-exports the numerical core; no module below
the interfaces imports it.
"""

# First, before the heavy imports: in a console command, Ctrl-C while importing is one line.
from orientflow import lifetime as _lifetime  # noqa: F401

# isort: split
from orientflow.homogeneous import homogeneous, homogeneous_linearised, homogeneous_steady_state
from orientflow.laws import Law, LinearZeta, Nadler
from orientflow.scenes import Scene, SceneError, kinematic_hopper, load_scene, save_scene
from orientflow.scenes.silo import conical_hopper, kinematic_silo
from orientflow.schemes import SCHEMES, SolverError, solve
from orientflow.scores import Scores, score, score_many
from orientflow.solution import Solution
from orientflow.tensors import check_realisable, rate, zeta
from orientflow.version import __version__  # noqa: F401  (orientflow.__version__)

__all__ = ["SCHEMES", "Law", "LinearZeta", "Nadler", "Scene", "SceneError", "Scores", "Solution",
           "SolverError", "check_realisable", "kinematic_hopper", "load_scene", "rate",
           "save_scene", "score", "score_many", "solve", "zeta",
           "homogeneous", "homogeneous_linearised", "homogeneous_steady_state", "conical_hopper",
           "kinematic_silo"]
