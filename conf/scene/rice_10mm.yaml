# Packaged scene rice_10mm (see `orientflow-scenes` for what it holds).
names: [rice_10mm]
