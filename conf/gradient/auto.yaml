# The default: estimates the velocity noise level from the field's high-frequency residual
# and smooths u, v with a Gaussian whose width follows it (none on clean data); see
# orientflow.gradients.Auto and docs/benchmarks.md (noise ladder).
_target_: orientflow.gradients.Auto
divergence_free: false
