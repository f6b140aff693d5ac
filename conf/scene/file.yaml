# Scenes from your own files: `orientflow scene=file scene.names=[/data/run7.h5]`
# (any path orientflow.load_scene reads; several paths make a multi-scene run).
names: ???
# The variable names of a .mat or .npz file where they are not orientflow's, e.g.
# `scene.mapping.u=vel_x scene.mapping.Q11=qxx` (null: the file uses orientflow's name).
mapping:
  x: null
  y: null
  u: null
  v: null
  Q11: null
  Q12: null
  r_g: null
  A_inlet: null
  measurement_valid: null
  window: null
  convention: null
  name: null
