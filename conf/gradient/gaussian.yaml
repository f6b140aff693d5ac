# Gaussian smoothing of u and v over sigma_nodes grid nodes, then finite differences;
# twicing: true uses the bias-corrected kernel 2G - G*G.
_target_: orientflow.gradients.Gaussian
sigma_nodes: 2.0
twicing: false
divergence_free: false
