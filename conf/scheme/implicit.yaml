# Backward Euler in y (thesis eq. 3.9) with banded Newton per row; first order, L-stable.
_target_: orientflow.schemes.implicit.Implicit
tol: 1.0e-10
max_iterations: 20
