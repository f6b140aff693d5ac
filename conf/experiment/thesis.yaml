# @package _global_
# Thesis Chapter 4 on the four packaged SYNTHETIC thesis-like scenes (rice and lentils, 10 and
# 15 mm): score the Nadler law, fit the linear-zeta law jointly from its Table 4.1 values
# (mean Err over the scenes), score the fitted law per scene, and write thesis_tables.md
# (shaped like Tables 4.1-4.3) and convergence.png into the run directory.
# Run: orientflow +experiment=thesis        (a few minutes on 2 cores; see docs/benchmarks.md)
defaults:
  - override /scene: thesis
  - override /law: linear_zeta
  - override /optimizer: nelder_mead
  - override /output: minimal

workflow: thesis

optimizer:
  budget: 300

fit:
  objective: err
  reduce: mean
  num_workers: 2
  constraints: none
  progress_interval_s: 10.0
