description: >-
  What CI checks with nbval: the quick profile's notebooks and code paths on the
  sample city, with fewer training epochs so that CI stays within its time.
parameters:
  dataroot: null
  version: v1.0-sumo
  seed: 0
  device: cpu
notebooks: {}
