# The four scenes of thesis Table 4.2: rice and lentils at 10 and 15 mm outlets.
names: [rice_10mm, rice_15mm, lentil_10mm, lentil_15mm]
label: thesis
