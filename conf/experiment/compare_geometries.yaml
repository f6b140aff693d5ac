# @package _global_
# Planar hopper against axisymmetric silo, both laws, for rice and lentils with a 10 mm
# outlet (slot or orifice): eight runs; then `orientflow-compare outputs` lists the geometry.
# Run with: orientflow -m +experiment=compare_geometries
defaults:
  - override /output: minimal

hydra:
  sweeper:
    params:
      scene: rice_10mm,silo_rice_10mm,lentil_10mm,silo_lentil_10mm
      law: nadler,linear_zeta
