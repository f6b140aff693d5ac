# @package solve
# The thesis's closure A4:D = (A:D) A (exact for aligned states; overpredicts alignment of
# partly ordered ones). The default: every scheme and its compiled kernels as before.
closure: quadratic
