# Least squares on the residual vector behind the objective (scipy least_squares, trust-region
# reflective, bounded, x_scale from the parameter ranges); forward-difference Jacobians, each
# one batch of solves.  The documented way to fit (docs/fitting.md).
_target_: orientflow.optimizers.LeastSquares
name: least_squares
budget: 400          # objective evaluations (each Jacobian costs one per free parameter)
time_limit_s: null   # s; no new batch starts after it
tol: 1.0e-6          # stop when the cost's relative reduction is <= tol (scipy ftol) ...
xtol: 1.0e-6         # ... or the step relative to the point is <= xtol ...
gtol: 1.0e-8         # ... or the scaled gradient is <= gtol
seed: 0              # of the Latin hypercube of the global phase
diff_step: 1.0e-3    # forward-difference step, fraction of each parameter's range
starts: 0            # global phase: Latin-hypercube starts in the bounds (0: none)
refine: 1            # local fits from the best this many of the start and the starts
distinct: 0.02       # end points further apart than this fraction of a range are distinct
explore: 0           # evaluations of a CMA-ES exploration before the local fit (0: none)
broyden: 0           # rank-one Jacobian updates between finite-difference ones (0: none)
