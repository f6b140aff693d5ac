# Packaged scene rice_15mm (see `orientflow-scenes` for what it holds).
names: [rice_15mm]
