# Nelder-Mead simplex (scipy), bounded, in range-scaled coordinates; deterministic.
# Sequential: with fit.num_workers > 1 only the scenes of one evaluation run in parallel.
_target_: orientflow.optimizers.NelderMead
name: nelder_mead
budget: 300          # objective evaluations, the start point included
time_limit_s: null   # s; no new evaluation starts after it
tol: 1.0e-4          # stop when the simplex's objective values differ by <= tol ...
xtol: 1.0e-4         # ... and its vertices by <= xtol of each parameter's range
seed: 0              # accepted like every optimizer's; Nelder-Mead uses no randomness
initial_step: 0.05   # initial simplex edge, fraction of each parameter's range
adaptive: false      # scipy's dimension-adapted coefficients
