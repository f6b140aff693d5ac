# Packaged scene beads_3mm_10mm (see `orientflow-scenes` for what it holds).
names: [beads_3mm_10mm]
