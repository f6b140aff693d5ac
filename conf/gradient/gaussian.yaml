# Gaussian smoothing of u and v over sigma_nodes grid nodes, then finite differences.
_target_: orientflow.gradients.Gaussian
sigma_nodes: 2.0
divergence_free: false
