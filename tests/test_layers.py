"""The package's layers: every module imports only from its own layer or below.

numerics (1) <- imaging (1.5) <- fitting (2) <- experiment (3) <- interfaces (4); imaging
(radiographs to scenes) may import numerics only.  Imports are read with ``ast`` from the
source, all of them: at module level, inside functions and classes, and under ``if
TYPE_CHECKING:`` (``tests/import_walk.py``, the walk that ``tests/test_import_graph.py``
uses too).  The package facade ``orientflow`` (``orientflow/__init__.py``) re-exports from
the layers, so it counts as the top layer: no module below the interfaces may import it
(``import orientflow``, or ``from orientflow import X`` where X is not a submodule).  There
is no allow-list.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from import_walk import PACKAGE, imported_modules, module_name, package_modules

FACADE = "orientflow"
NUMERICS, IMAGING, FITTING, EXPERIMENT, INTERFACES = 1, 1.5, 2, 3, 4
LAYER_NAMES = {NUMERICS: "numerics", IMAGING: "imaging", FITTING: "fitting",
               EXPERIMENT: "experiment", INTERFACES: "interfaces"}
# The numerics' own sub-layers, bottom up (each imports only its own or lower ones):
# foundations, tensors, projections and closures, velocity fields (noise, estimators, derivative
# matrices, Kinematics), scenes as plain data and their files, laws, the march (schemes and
# the Solution it returns), what is computed from solutions (scores, references, the
# closure-free distribution), and the
# synthetic scene generation on top (it calls the solver): ``synthetic/``, and
# ``scenes.truth``, which re-exports its truth law for configs written before it moved.
NUMERICS_SUBLAYERS = {
    1.0: ("errors", "isolation", "lifetime", "version"),
    1.05: ("tensors", "projections", "closures"),
    1.1: ("derivatives", "divergence", "gradients", "kinematics"),
    1.15: ("scenes",),
    1.2: ("laws",),
    1.25: ("schemes", "solution"),
    1.3: ("scores", "reference", "homogeneous", "odf"),
    1.35: ("synthetic", "scenes.truth"),
}
SUBLAYER_NAMES = {1.0: "foundations", 1.05: "tensors", 1.1: "velocity", 1.15: "scenes",
                  1.2: "laws", 1.25: "schemes", 1.3: "scores", 1.35: "synthetic scenes"}
# Module (or package) -> layer; a module belongs to the longest prefix that names it.
LAYERS = {
    **{f"orientflow.{name}": sublayer for sublayer, names in NUMERICS_SUBLAYERS.items()
       for name in names},
    "orientflow.imaging": IMAGING,
    "orientflow.optimizers": FITTING,
    "orientflow.fitting": FITTING,
    "orientflow.experiment": EXPERIMENT,
    **{f"orientflow.{name}": INTERFACES for name in (
        "app", "__main__", "compare", "artifacts", "figures", "report", "naming",
        "law_template", "runs", "uncertainty_report")},
    FACADE: INTERFACES,
}


def layer_name(layer: float) -> str:
    """``numerics/velocity`` for a numerics sub-layer, else the layer's name."""
    if layer in SUBLAYER_NAMES:
        return f"numerics/{SUBLAYER_NAMES[layer]}"
    return LAYER_NAMES[layer]


def layer_of(module: str) -> float | None:
    """The layer of ``module`` (None: a module no layer claims)."""
    if module == FACADE:
        return LAYERS[FACADE]
    best = max((prefix for prefix in LAYERS if prefix != FACADE
                and (module == prefix or module.startswith(prefix + "."))),
               key=len, default=None)
    return None if best is None else LAYERS[best]


@dataclass
class Violation:
    module: str
    line: int
    imported: str
    reason: str

    def __str__(self) -> str:
        return f"{self.module}:{self.line} imports {self.imported}: {self.reason}"


def check_module(source: str, module: str, *, is_package: bool = False,
                 root: Path = PACKAGE) -> list[Violation]:
    """Every import of ``source`` that breaks the layering."""
    own = layer_of(module)
    if own is None:
        return [Violation(module, 0, "", "no layer claims this module; add it to LAYERS")]
    found = []
    for line, target in imported_modules(source, module, is_package=is_package, root=root):
        if target == FACADE and own <= FITTING:
            found.append(Violation(module, line, target, f"a {layer_name(own)} module imports "
                                   "the package facade; import the defining module"))
            continue
        theirs = layer_of(target)
        if theirs is None:
            found.append(Violation(module, line, target, "no layer claims the imported module"))
        elif theirs > own:
            found.append(Violation(module, line, target, f"{layer_name(own)} imports "
                                   f"{layer_name(theirs)}, a higher layer"))
    return found


def test_every_module_imports_only_its_own_layer_or_below():
    violations = []
    for path in package_modules():
        violations += check_module(path.read_text(), module_name(path),
                                   is_package=path.name == "__init__.py")
    assert not violations, "imports against the layers:\n" + "\n".join(map(str, violations))


def test_every_layer_has_modules_and_every_module_a_layer():
    names = [module_name(path) for path in package_modules()]
    assert all(layer_of(name) is not None for name in names)
    assert {layer_of(name) for name in names} == set(LAYER_NAMES) - {NUMERICS} | set(
        SUBLAYER_NAMES)


# -- the checker itself catches what it is for ----------------------------------------------
@pytest.mark.parametrize(("module", "source", "imported"), [
    # a numerics module reaching up, at module level, in a function, under TYPE_CHECKING
    ("orientflow.scores", "from orientflow.fitting.driver import fit\n",
     "orientflow.fitting.driver"),
    ("orientflow.schemes.march", "def f():\n    import orientflow.app\n", "orientflow.app"),
    ("orientflow.laws.base", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
     "    from orientflow.experiment.run import RunOutcome\n", "orientflow.experiment.run"),
    # a submodule named through its package, and a relative import
    ("orientflow.fitting.driver", "from orientflow import figures\n", "orientflow.figures"),
    ("orientflow.fitting.driver", "from ..experiment import build\n",
     "orientflow.experiment.build"),
    ("orientflow.experiment.run", "from orientflow.app import run\n", "orientflow.app"),
    # the facade, from numerics and from fitting
    ("orientflow.synthetic.generate", "def f():\n    from orientflow import __version__\n",
     "orientflow"),
    ("orientflow.fitting.objective", "import orientflow\n", "orientflow"),
    # imaging sits below fitting, above numerics
    ("orientflow.imaging.measure", "from orientflow.fitting.driver import fit\n",
     "orientflow.fitting.driver"),
    ("orientflow.scenes.io", "from orientflow.imaging.stack import read_stack\n",
     "orientflow.imaging.stack"),
    # inside the numerics: a scene computing with the march, the velocity layer typing a
    # scene, a scene reading a law; the synthetic generators may call the solver
    ("orientflow.scenes.scene", "def f():\n    from orientflow.schemes.march import solve\n",
     "orientflow.schemes.march"),
    ("orientflow.gradients", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
     "    from orientflow.scenes.scene import Scene\n", "orientflow.scenes.scene"),
    ("orientflow.scenes.hopper", "from orientflow.laws.nadler import Nadler\n",
     "orientflow.laws.nadler"),
])
def test_the_checker_catches_a_synthetic_back_edge(module, source, imported):
    (violation,) = check_module(source, module)
    assert violation.imported == imported


def test_the_checker_accepts_downward_and_same_layer_imports():
    source = ("import numpy as np\nfrom orientflow.laws.base import Law\n"
              "from orientflow.fitting.results import FitResult\nfrom . import config\n")
    assert check_module(source, "orientflow.experiment.run") == []
    assert check_module("import orientflow\nfrom orientflow import solve\n",
                        "orientflow.compare") == []
    assert check_module("", "orientflow.unclaimed")[0].reason.startswith("no layer")
    assert check_module("from orientflow.schemes.march import solve\n",
                        "orientflow.synthetic.generate") == []
