# @package solve
# Cintra and Tucker's orthotropic fitted closure (ORF), in the principal frame of A; not
# smooth where two eigenvalues of A meet (docs/model.md section 11). Marches with numpy.
closure: orf
