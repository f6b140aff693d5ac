"""Scenes: the input of a solve (grid, velocity, grain, inlet) and its measurement.

``load_scene(name_or_path)`` gives a packaged SYNTHETIC scene by name (``PACKAGED_SCENES``)
or reads a scene file (HDF5, docs/scene-format.md) or a MATLAB/NumPy file through the
importers; ``save_scene`` writes the HDF5 scene file.
"""

from orientflow.scenes.hopper import hopper_velocity, inlet_orientation, kinematic_hopper
from orientflow.scenes.io import (
    PACKAGED_SCENES,
    SYNTHETIC_NOTICE,
    describe,
    load_scene,
    read_scene,
    save_scene,
)
from orientflow.scenes.scene import THESIS_WINDOW, Scene, SceneError
from orientflow.scenes.silo import conical_hopper, kinematic_silo, silo_velocity

__all__ = ["PACKAGED_SCENES", "SYNTHETIC_NOTICE", "THESIS_WINDOW", "Scene", "SceneError",
           "describe", "hopper_velocity", "inlet_orientation", "kinematic_hopper", "load_scene",
           "read_scene", "save_scene", "conical_hopper", "kinematic_silo", "silo_velocity"]
