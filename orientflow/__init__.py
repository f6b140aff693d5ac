"""orientflow: continuum models of grain orientation in steady hopper flows.

Data flows one way: scene -> kinematics -> scheme(law) -> solution -> scores -> artifacts.
The code is in four layers, each importing only its own and those below it
(``tests/test_layers.py`` checks it): numerics (tensors, projections, gradients, kinematics,
laws, schemes, scenes, scores, reference, homogeneous), fitting (``orientflow.optimizers``,
``orientflow.fitting``), experiment (``orientflow.experiment``: config, building, workflows)
and interfaces (``orientflow.app``, ``compare``, ``artifacts``, ``figures``, ``report``,
``naming``, ``law_template``).  This facade re-exports the numerical core; no module below
the interfaces imports it.

Besides the core it names what the documents use: :func:`fit` and :class:`FitResult` (the
fitting layer, loaded on first use), the laws, the :class:`Scheme` contract and the
velocity-gradient estimators.
"""

# First, before any other import: in a console command, Ctrl-C while importing is one line.
# Set here with builtins only, before even lifetime.py is found and loaded (a Ctrl-C while
# that happened was Python's traceback); lifetime takes over at once (its docstring).
# ruff: noqa: E402  (every import below comes after this handler, on purpose)
import _signal
import sys as _sys


def _interrupted_while_importing(signum: int, frame: object) -> None:
    name = _sys.argv[0].rpartition("/")[2] if _sys.argv else "orientflow"
    print(f"{name}: interrupted by the user (Ctrl-C)", file=_sys.stderr)
    raise SystemExit(130)


if (_sys.argv and _sys.argv[0].rpartition("/")[2].startswith("orientflow")
        and _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler):
    _signal.signal(_signal.SIGINT, _interrupted_while_importing)

from orientflow import lifetime as _lifetime  # noqa: F401

# isort: split
import importlib
from typing import TYPE_CHECKING, Any

from orientflow.gradients import (
    Auto,
    FiniteDifference,
    Gaussian,
    GradientEstimator,
    SavitzkyGolay,
    SmoothingSpline,
)
from orientflow.homogeneous import homogeneous, homogeneous_linearised, homogeneous_steady_state
from orientflow.laws import Law, LawInputs, Nadler, Parameter
from orientflow.scenes import Scene, SceneError, kinematic_hopper, load_scene, save_scene
from orientflow.scenes.silo import conical_hopper, kinematic_silo
from orientflow.schemes import SCHEMES, SolveOptions, SolverError, solve
from orientflow.scores import Scores, score, score_many
from orientflow.solution import Solution
from orientflow.tensors import check_realisable, rate, zeta
from orientflow.version import __version__  # noqa: F401  (orientflow.__version__)

__all__ = ["SCHEMES", "Law", "LinearZeta", "Nadler", "Scene", "SceneError", "Scores", "Solution",
           "SolveOptions", "SolverError",
           "check_realisable", "kinematic_hopper", "load_scene", "rate",
           "save_scene", "score", "score_many", "solve", "zeta",
           "homogeneous", "homogeneous_linearised", "homogeneous_steady_state", "conical_hopper",
           "kinematic_silo"]

# The public names beyond the numerical core: the laws, the scheme contract, the gradient
# estimators, and the fit (resolved by __getattr__ below).
from orientflow.schemes.base import Scheme  # noqa: E402

if TYPE_CHECKING:
    from orientflow.fitting.driver import fit
    from orientflow.fitting.results import FitResult
    from orientflow.laws import FlowType, LinearZeta, Spline

__all__ += ["Auto", "FiniteDifference", "FitResult", "FlowType", "Gaussian",
            "GradientEstimator", "LawInputs", "Parameter", "SavitzkyGolay", "Scheme",
            "SmoothingSpline", "Spline", "fit"]

# fit and FitResult load the fitting layer (its optimizers import scipy.stats): 0.6 s of CPU
# on top of the 1.1 s that `import orientflow` takes (/usr/bin/time, median of 3), so they are
# imported when first used, not with the package; so are the laws a run may not use
# (orientflow/laws/__init__.py).
_ON_FIRST_USE = {"fit": "orientflow.fitting.driver", "FitResult": "orientflow.fitting.results",
                 "FlowType": "orientflow.laws", "LinearZeta": "orientflow.laws",
                 "Spline": "orientflow.laws"}


def __getattr__(name: str) -> Any:
    if name in _ON_FIRST_USE:
        return getattr(importlib.import_module(_ON_FIRST_USE[name]), name)
    raise AttributeError(f"module 'orientflow' has no attribute {name!r}")
