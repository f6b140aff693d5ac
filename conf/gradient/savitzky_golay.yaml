# Savitzky-Golay: a local least-squares polynomial of degree `order` over `window` nodes,
# along x then y; then finite differences.
_target_: orientflow.gradients.SavitzkyGolay
window: 13
order: 3
divergence_free: false
