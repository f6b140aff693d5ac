# The three rice scenes (10, 12, 15 mm outlets): a joint fit shares one law across them.
names: [rice_10mm, rice_12mm, rice_15mm]
label: rice
