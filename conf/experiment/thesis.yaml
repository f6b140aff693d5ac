# @package _global_
# Thesis Chapter 4 on the four packaged SYNTHETIC thesis-like scenes (rice and lentils, 10 and
# 15 mm): score the Nadler law, fit the linear-zeta law jointly from its Table 4.1 values
# (mean Err over the scenes), score the fitted law per scene, and write thesis_tables.md
# (shaped like Tables 4.1-4.3) and convergence.png into the run directory.
# Run: orientflow +experiment=thesis        (a few minutes on 2 cores; see docs/fitting.md)
defaults:
  - override /scene: thesis
  - override /law: linear_zeta
  - override /optimizer: nelder_mead
  - override /output: minimal

workflow: thesis

# Still Nelder-Mead on Err: on these scenes least squares from Table 4.1 stops by tolerance
# in a worse local minimum, a corner of eq. 3.20's edges (mean Err 293, data sum of squares
# 155, where Nelder-Mead's point has 145 and 54: both estimators rank them alike; started
# there, least squares stays), so the preset keeps the optimizer that finds the better
# corner (docs/fitting.md, "Why least squares ends above Nelder-Mead here").
optimizer:
  budget: 150

# The inlets' out-of-plane fraction f is estimated per scene for the start law, the law is
# fitted with f held, f is estimated again for the fitted law and the fit goes on from there
# (two rounds of 150 evaluations, both kept in fit/history with a "round" column);
# docs/lifts.md.
inlet:
  fraction: fit
  rounds: 2

fit:
  objective: err
  reduce: mean
  num_workers: 2
  inlet_fraction: fixed
  # Thesis eq. 3.20 (0 < lam sign(r_g) < 1, psi > 0) as a penalty, which keeps Nelder-Mead
  # from Table 4.1 out of psi < 0, where the march fails (measured on the generator-1
  # scenes, docs/benchmarks.md, Fitting).  fit.constraints=none reproduces the thesis's
  # unconstrained search.
  constraints: penalty
  progress_interval_s: 10.0
