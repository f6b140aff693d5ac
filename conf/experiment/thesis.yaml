# @package _global_
# Thesis Chapter 4 on the four packaged SYNTHETIC thesis-like scenes (rice and lentils, 10 and
# 15 mm): score the Nadler law, fit the linear-zeta law jointly from its Table 4.1 values
# (mean Err over the scenes), score the fitted law per scene, and write thesis_tables.md
# (shaped like Tables 4.1-4.3) and convergence.png into the run directory.
# Run: orientflow +experiment=thesis        (a minute or two on 2 cores; see docs/fitting.md)
defaults:
  - override /scene: thesis
  - override /law: linear_zeta
  - override /optimizer: least_squares_global
  - override /output: minimal

workflow: thesis

# Least squares on the residual vector, stopping by tolerance (the budget, 400, is a cap).
# Its search stays inside eq. 3.20 (fit.constraints=feasible below).  From Table 4.1 the
# nearest minimum is a worse one (psi = 0 for rice), so a global phase comes first: 24
# seeded Latin-hypercube points of the search box, evaluated as one batch, and local fits
# from the best two distinct ones (starts 24, refine 2; no CMA-ES exploration, explore 0).
# From the best one alone, seed 0 ends in a local minimum at mean Err 177.3 on the
# packaged scenes.  Between finite-difference Jacobians (9 columns), 3 Broyden rank-one
# updates, which cost no solve; a fit that converges on an updated Jacobian is confirmed
# with finite differences.  On the packaged scenes seeds 0, 1, 2 reach mean Err 131.7,
# 131.6 and 139.5 (a second minimum, psi_b 0.32); none a corner (docs/fitting.md, "The
# thesis preset").  Compare optimizer.seed=0,1,2 before quoting a fit.
# optimizer=nelder_mead (or cma) still works with the preset.
optimizer:
  explore: 0
  starts: 24
  refine: 2
  broyden: 3

# The inlets' out-of-plane fraction f: estimated per scene for the start law, then fitted
# jointly with the law, one per scene (fit.inlet_fraction=fit; docs/lifts.md).
inlet:
  fraction: fit
  rounds: 1

fit:
  objective: err
  reduce: mean
  num_workers: 2
  inlet_fraction: fit
  # Thesis eq. 3.20 (0 <= lam sign(r_g) <= 1, psi >= 0) by construction: the optimizer
  # searches a box mapped onto the linear-zeta laws that satisfy it on the scenes' r_g,
  # so no candidate has psi < 0, where the march fails (for a law without such a map,
  # law=spline or flow_type, it is a penalty; fit.constraints=none: the thesis's
  # unconstrained search).
  constraints: feasible
  progress_interval_s: 10.0
