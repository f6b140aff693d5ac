# Packaged axisymmetric scene silo_lentil_15mm: a SYNTHETIC flat-bottomed silo, r-z half-plane (see `orientflow-scenes list silo_lentil_15mm`).
names: [silo_lentil_15mm]
