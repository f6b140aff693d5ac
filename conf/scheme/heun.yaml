# Explicit trapezoidal rule (RK2) in y; second order.
_target_: orientflow.schemes.explicit.Heun
