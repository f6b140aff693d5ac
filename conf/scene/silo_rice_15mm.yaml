# Packaged axisymmetric scene silo_rice_15mm: a SYNTHETIC flat-bottomed silo, r-z half-plane (see `orientflow-scenes list silo_rice_15mm`).
names: [silo_rice_15mm]
