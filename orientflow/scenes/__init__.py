"""Scenes: the input of a solve (grid, velocity, grain, inlet) and its measurement."""

from orientflow.scenes.hopper import hopper_velocity, inlet_orientation, kinematic_hopper
from orientflow.scenes.scene import THESIS_WINDOW, Scene, SceneError

__all__ = ["THESIS_WINDOW", "Scene", "SceneError", "hopper_velocity", "inlet_orientation",
           "kinematic_hopper"]
