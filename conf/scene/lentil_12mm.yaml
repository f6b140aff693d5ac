# Packaged scene lentil_12mm (see `orientflow-scenes` for what it holds).
names: [lentil_12mm]
