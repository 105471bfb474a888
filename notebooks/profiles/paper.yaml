description: >-
  nuScenes v1.0-trainval with the paper's schedule: 12 epochs, batch 256,
  rotation augmentation, on a GPU.
parameters:
  dataroot: /data/sets/nuscenes   # override with --dataroot
  version: v1.0-trainval
  seed: 0
  device: cuda
notebooks: {}
