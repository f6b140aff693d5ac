# Crank-Nicolson on the linearised variable B: one banded solve per step, second order in y.
_target_: orientflow.schemes.linearised.CrankNicolsonLinear
x_order: 2   # order of d/dx in the advection term: 2 or 4
