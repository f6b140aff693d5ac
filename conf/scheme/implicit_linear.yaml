# Backward Euler on the linearised variable B (A = B / tr B): one banded solve per step, no
# Newton; exact linearisation for A-independent laws (Nadler), frozen (lam, psi) otherwise.
_target_: orientflow.schemes.linearised.ImplicitLinear
x_order: 2   # order of d/dx in the advection term: 2 or 4
