# Cubic smoothing splines along x then y, each line's smoothing chosen by generalised
# cross-validation; then finite differences.  Slower than the filters.
_target_: orientflow.gradients.SmoothingSpline
divergence_free: false
