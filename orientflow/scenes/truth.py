"""Kept for configs and runs written before the synthetic generators left
:mod:`orientflow.scenes`: ``law._target_=orientflow.scenes.truth.SceneTruth`` still builds the
packaged scenes' truth law, which lives in :mod:`orientflow.synthetic.truth`."""

from orientflow.synthetic.truth import SceneTruth

__all__ = ["SceneTruth"]
