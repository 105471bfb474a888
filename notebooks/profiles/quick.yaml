description: >-
  The embedded SUMO sample city on CPU; the whole book in at most 15 minutes
  on a 2-core machine from a warm environment.
parameters:
  dataroot: null        # null = the embedded sample city, built or reused in cache/sample_city
  version: v1.0-sumo    # dataset version folder
  seed: 0               # seed of every random choice
  device: cpu           # torch device
notebooks: {}
