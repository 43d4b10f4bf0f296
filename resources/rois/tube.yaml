# ROIs of the bundled deforming-tube example (tube axis = x, centred on the origin,
# radius 2 mm). Spheres of radius 3 mm centred on the axis take in a ring of wall.
rois:
  - name: R1
    label: pull centre (x = 0 mm)
    center_mm: [0.0, 0.0, 0.0]
    radius_mm: 3.0
  - name: R2
    label: proximal (x = -10 mm)
    center_mm: [-10.0, 0.0, 0.0]
    radius_mm: 3.0
  - name: R3
    label: distal (x = +10 mm)
    center_mm: [10.0, 0.0, 0.0]
    radius_mm: 3.0
