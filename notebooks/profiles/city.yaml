description: >-
  The paper's study on the embedded sample city, at the paper's schedule: 12
  epochs, batch 256, rotation augmentation, the frequency multiplier, every
  training and test example, 2000 KDE samples, most_likely_z as the
  most-likely prediction, three seeds of every scheme; with one deviation,
  three shuffled passes over the pedestrians' training examples per epoch
  (results/city_study/README.md says why). On this schedule a run
  takes hours of CPU; the committed study (results/city_study) is trained run
  by run with `riskpred train` on these settings, and the book reads it.
baseline_seeds: [0, 1, 2]
scheme_seeds: all                 # every scheme on every seed
parameters:
  dataroot: null
  version: v1.0-sumo
  city_seed: 0
  device: cpu
  epochs: 12
  frequency_multiplier: true
  train_stride: 1
  passes: {PEDESTRIAN: 3}
  eval_stride: 1
  batch_size: 256
  kde_samples: 2000
  results_dir: cache/experiments/city
  bootstrap_resamples: 2000
notebooks: {}
