# Scalars plus the 2D maps (angle, ordering, error maps) and the principal-angle figure.
level: maps
plots: [angles]
dpi: 120
