# The four axisymmetric silos (rice and lentils, 10 and 15 mm orifices): a joint fit shares
# one law across them.
names: [silo_rice_10mm, silo_rice_15mm, silo_lentil_10mm, silo_lentil_15mm]
label: silo
