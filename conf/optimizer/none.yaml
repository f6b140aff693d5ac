# Solve and score only: no fitting.  Optimisers (nelder_mead, cma, ...) set a _target_.
name: none
