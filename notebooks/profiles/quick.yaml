description: >-
  The embedded SUMO sample city on CPU; the whole book in at most 15 minutes
  on a 2-core machine from a warm environment. make book runs two notebooks
  at once (riskpred book --jobs 2), each kernel with one torch thread.
  The runs of chapter 03 are a training demonstration, not the study
  (results/city_study), so their data are cut to fit the budget.
baseline_seeds: [0, 1, 2]
parameters:
  dataroot: null                          # null: the embedded sample city, built or reused in cache/sample_city
  version: v1.0-sumo                      # dataset version folder
  city_seed: 0                            # sample-city seed
  device: cpu                             # torch device
  torch_threads: 1                        # two notebooks share the two cores (make book --jobs 2)
  epochs: 2                               # training epochs per run
  frequency_multiplier: false   # no repeated curvy tracks (they multiply vehicle examples ~8x)
  train_stride: 10              # train on every 10th timestep's examples (the book within 15 minutes)
  eval_stride: 4                # evaluate the test examples of every 4th timestep
  batch_size: 256                         # examples per batch
  kde_samples: 50                         # samples per test example for KDE NLL (the paper: 2000)
  results_dir: cache/experiments/quick    # where the runs of this profile go
  bootstrap_resamples: 2000               # paired-bootstrap resamples per table cell
notebooks:                              # per-notebook overrides
  05_released_models:
    eval_stride: 12                 # the four released models on every 12th test timestep (the book within 15 minutes)
    kde_samples: 50
    eth_ucy_scenes: [eth, hotel, zara1, zara2]  # univ (24,334 agents) would take half the chapter; the city and paper profiles evaluate all five
    bootstrap_resamples: 500
