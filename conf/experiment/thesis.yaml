# @package _global_
# Thesis Chapter 4 on the four packaged SYNTHETIC thesis-like scenes (rice and lentils, 10 and
# 15 mm): score the Nadler law, fit the linear-zeta law jointly from its Table 4.1 values
# (mean Err over the scenes), score the fitted law per scene, and write thesis_tables.md
# (shaped like Tables 4.1-4.3) and convergence.png into the run directory.
# Run: orientflow +experiment=thesis        (see docs/fitting.md for what it costs)
defaults:
  - override /scene: thesis
  - override /law: linear_zeta
  - override /optimizer: least_squares
  - override /output: minimal

workflow: thesis

# Least squares from Table 4.1, stopping by its tolerances (the budget is a safety net).
optimizer:
  budget: 400

# Each scene's inlet out-of-plane fraction f is a parameter of the fit (fit.inlet_fraction:
# fit), started from its estimate for the start law: one round.  docs/lifts.md.
inlet:
  fraction: fit
  rounds: 1

fit:
  objective: err
  reduce: mean
  num_workers: 2
  inlet_fraction: fit
  # Thesis eq. 3.20 (0 < lam sign(r_g) < 1, psi > 0) as a penalty, which keeps the search
  # from Table 4.1 out of psi < 0, where the march fails.  fit.constraints=none reproduces
  # the thesis's unconstrained search.
  constraints: penalty
  progress_interval_s: 10.0
