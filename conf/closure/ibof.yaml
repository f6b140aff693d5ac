# @package solve
# Chung and Kwon's invariant-based fitted closure (IBOF): the closest of these to the
# closure-free distribution (docs/model.md section 11). Marches with numpy.
closure: ibof
