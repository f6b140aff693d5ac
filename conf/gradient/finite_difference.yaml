# No smoothing: second-order finite differences of the raw u, v (the thesis's estimator).
_target_: orientflow.gradients.FiniteDifference
divergence_free: false
