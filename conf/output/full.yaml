# Everything: the 3D tensor fields A, valid and stagnant masks, all maps, all figures.
level: fields
plots: [angles, glyphs, errors, ordering]
dpi: 120
