# Data-driven law (orientflow.laws.Spline): lam / r_g and psi cubic in zeta through the knot
# values at zeta = 0, 1/3, 2/3, 1 (the fit parameters); defaults: Nadler's law for rice.
_target_: orientflow.laws.Spline
smoothness: 0.01     # weight of the knots' second-difference penalty in the fit objective
shape: monotone      # monotone (PCHIP, no overshoot) or free (natural cubic)
lam0: 1.3
lam1: 1.3
lam2: 1.3
lam3: 1.3
psi0: 0.17
psi1: 0.17
psi2: 0.17
psi3: 0.17
