# Least squares (least_squares.yaml) after a short seeded CMA-ES exploration of the search
# box, whose best point it starts from: for starts whose nearest minimum is a local one (the
# thesis preset's, docs/fitting.md).  name stays least_squares, the optimizer's.
defaults:
  - least_squares
  - _self_

explore: 60          # evaluations of the CMA-ES exploration (of the budget)
