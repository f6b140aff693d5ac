# CMA-ES (nevergrad ParametrizedCMA: plain CMA-ES, not the NGOpt meta-optimizer), seeded,
# bounds on the parametrisation.  A generation is one batch: fit.num_workers processes
# evaluate it and the history does not depend on their number.
_target_: orientflow.optimizers.CMA
name: cma
budget: 600          # objective evaluations, the start point included
time_limit_s: null   # s; no new generation starts after it
tol: 1.0e-4          # stop when one generation's objective values differ by <= tol ...
xtol: 1.0e-4         # ... and its points by <= xtol of each parameter's range
seed: 0
scale: 1.0           # initial std = 0.05 * scale * (upper - lower)
popsize: null        # default 4 + int(3 ln n_parameters)
elitist: false
