# A law nonlinear in zeta and r_g that keeps |lam| < 1 and psi > 0 (plugin example).
_target_: orientflow_saturating_law.SaturatingZeta
lam_a: 1.83
lam_b: 0.0
psi_a: 0.85
psi_r: 4.0
psi_b: 0.0
