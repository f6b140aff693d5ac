# Scalars only (config, provenance, scores, timings, diagnostics); no maps, no plots.
level: scalars
plots: []
dpi: 120
