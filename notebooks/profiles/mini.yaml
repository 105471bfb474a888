description: >-
  nuScenes v1.0-mini at a dataroot given with --dataroot (or RISKPRED_DATAROOT).
parameters:
  dataroot: /data/sets/nuscenes   # override with --dataroot
  version: v1.0-mini
  seed: 0
  device: cpu
notebooks: {}
