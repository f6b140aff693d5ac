# Backward Euler in y, each row solved by scipy's fsolve (the thesis's MATLAB approach); slow.
_target_: orientflow.schemes.fsolve.ImplicitFsolve
tol: 1.0e-10
