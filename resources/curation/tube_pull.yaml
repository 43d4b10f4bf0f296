# Curation of the bundled tube_pull example, applied once at t = 0 and then locked.
# Entries are rest positions (mm), matched to the nearest vertex within tolerance_mm,
# so the file survives re-clustering. Every entry must match something.
tolerance_mm: 0.5
remove_clusters:
  - [5.692, 0.266, 1.993]            # one bead, as an example of deleting an extraneous cluster
remove_edges:
  - [[11.615, -1.076, -1.675], [11.827, 1.07, 1.691]]   # an edge spanning the lumen
crop:
  planes:                            # standardise the analysed length to |x| <= 16 mm
    - {point: [-16.0, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}
    - {point: [16.0, 0.0, 0.0], normal: [-1.0, 0.0, 0.0]}
