# Forward Euler in y, central differences in x (thesis eq. 3.8; FTCS for the advection).
_target_: orientflow.schemes.explicit.Explicit
