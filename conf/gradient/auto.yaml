# The default: estimates the velocity noise level from the field's high-frequency residual;
# on clean data (noise below 2.5e-4 of max |v|) it differentiates the field as it is, on
# noisy data it smooths u, v with a bias-corrected Gaussian whose width follows the noise
# and projects them onto divergence-free fields.  See orientflow.gradients.Auto and the
# noise ladder in docs/benchmarks.md.
_target_: orientflow.gradients.Auto
divergence_free: true
