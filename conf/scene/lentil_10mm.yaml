# Packaged scene lentil_10mm (see `orientflow-scenes` for what it holds).
names: [lentil_10mm]
