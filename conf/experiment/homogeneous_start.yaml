# @package _global_
# The thesis's own optimization start (its Figs. 3.3, 3.4): fit the linear-zeta law (eq. 3.21)
# to homogeneous steady states -- lam, psi of Nadler et al. (eq. 2.15) and the ordering zeta
# of the model's steady state in simple shear (orientflow.homogeneous_steady_state) -- by
# linear least squares, write homogeneous_start.md/.json/.png into the run directory, then
# score the start law on the run's scenes (the four thesis scenes).
# Run: orientflow +experiment=homogeneous_start
defaults:
  - override /scene: thesis
  - override /law: linear_zeta
  - override /output: minimal

workflow: homogeneous_start
