# Semi-Lagrangian row step: departure points along the characteristics, limited cubic
# interpolation, exact B-form update; realisable by construction (orientflow.schemes.semi_lagrangian).
_target_: orientflow.schemes.semi_lagrangian.SemiLagrangian
