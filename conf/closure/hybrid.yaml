# @package solve
# Advani and Tucker's hybrid closure: (1 - f) linear + f quadratic, f = 1 - 27 det A.
# Marches with numpy (no compiled kernels); docs/model.md section 11.
closure: hybrid
