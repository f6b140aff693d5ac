# Nadler et al. 2018 (thesis eq. 2.15); no free parameters.
_target_: orientflow.laws.Nadler
