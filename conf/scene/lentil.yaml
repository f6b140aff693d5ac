# The three lentil scenes (10, 12, 15 mm outlets).
names: [lentil_10mm, lentil_12mm, lentil_15mm]
label: lentil
