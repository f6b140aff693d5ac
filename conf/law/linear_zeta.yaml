# The thesis's linear-zeta law (eq. 3.21); defaults are the fitted values of Table 4.1.
_target_: orientflow.laws.LinearZeta
lam_a: 0.17609
lam_b: 2.1336
psi_a: -1.1723
psi_b: -1.4416
psi_c: 1.3951
