"""From X-ray radiographs to a scene: orientation, velocity and synthetic radiographs.

A sub-layer above the numerics and below fitting: modules here import numpy, scipy and
orientflow's numerics only.  This file imports nothing, so ``import orientflow.imaging``
stays light; the heavy parts load where they are used:

- :mod:`orientflow.imaging.stack`: reading radiograph stacks (``.npy``, multi-page TIFF,
  DynamiX ``.seq`` with its ``.log``), dark and flat correction, masks.
- :mod:`orientflow.imaging.orientation`: the spectral structure tensor of image patches
  (Q11, Q12 per patch, averaged over frames) and its magnitude calibration.
- :mod:`orientflow.imaging.velocity`: image velocimetry with OpenPIV (the optional extra
  ``imaging``), validated and ensemble-averaged, with a frame gap chosen per region.
- :mod:`orientflow.imaging.measure`: both fields on one grid as a scene, and the
  ``orientflow-measure`` command.
- :mod:`orientflow.imaging.synthetic`: radiograph sequences with known truth.

Image conventions: rows point down (gravity, the scene's +y), column 0 is the left edge (the
scene's x = column * pixel size); frames are transmitted intensity, shape
``(frames, rows, cols)``.  See docs/imaging.md.
"""
