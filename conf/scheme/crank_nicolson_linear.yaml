# Crank-Nicolson on the linearised variable B: one banded solve per step, second order in y.
_target_: orientflow.schemes.linearised.CrankNicolsonLinear
# The default before issue 9 (with x_order 4): on the work-precision Pareto front at the
# thesis grid for every scene/law pair measured (docs/benchmarks.md, issue 6); not
# realisable by construction on noisy velocity fields.
x_order: 4   # order of d/dx in the advection term: 2 or 4
