# Packaged scene lentil_15mm (see `orientflow-scenes` for what it holds).
names: [lentil_15mm]
