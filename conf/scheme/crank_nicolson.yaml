# Trapezoidal rule in y with banded Newton per row; second order, A-stable.
_target_: orientflow.schemes.implicit.CrankNicolson
tol: 1.0e-10
max_iterations: 20
