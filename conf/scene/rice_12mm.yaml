# Packaged scene rice_12mm (see `orientflow-scenes` for what it holds).
names: [rice_12mm]
