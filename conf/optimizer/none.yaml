# Solve and score only: no fitting.  Optimizers (nelder_mead, cma, ...) set a _target_.
name: none
# The keys every optimizer config has (orientflow.optimizers.Optimizer's arguments), unused
# here: a sweep such as `-m optimizer=nelder_mead,cma optimizer.budget=60` applies its plain
# overrides to this default config first, so each key must exist in every option.
budget: 300          # objective evaluations, the start point included
time_limit_s: null   # s
tol: 1.0e-4
xtol: 1.0e-4
seed: 0
