# lam, psi depending on the flow type (|D'| - |W|)/(|D'| + |W|) and zeta (orientflow.laws.FlowType);
# the defaults are Nadler's law at every flow type (Nadler et al. fitted simple shear only).
_target_: orientflow.laws.FlowType
lam_a: 1.83
lam_b: 0.0
lam_f: 0.0
psi_a: 0.85
psi_r: 4.0
psi_f: 0.0
