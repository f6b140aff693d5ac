# Discrete smoothing splines along x then y, each axis's smoothing chosen by generalised
# cross-validation (no noise estimate needed); then finite differences.
_target_: orientflow.gradients.SmoothingSpline
divergence_free: false
