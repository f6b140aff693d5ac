# The default scheme: semi-Lagrangian march along the characteristics with exact local steps
# of the linearised model (A = B / tr B).  Realisable by construction (symmetric, trace 1,
# eigenvalues in [0, 1]) for any velocity field and Courant number when psi >= 0; second
# order in y, limited cubic interpolation in x.  No options.  docs/benchmarks.md measures it.
_target_: orientflow.schemes.semi_lagrangian.SemiLagrangian
