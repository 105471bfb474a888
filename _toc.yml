# The single copy of the table of contents (book/_toc.yml is a symlink here).
format: jb-book
root: intro
parts:
  - caption: The study
    chapters:
      - file: method
      - file: notebooks/01_data_analysis
      - file: notebooks/02_risk_heatmap
      - file: experiments
        sections:
          - glob: notebooks/03_experiment_*
      - file: notebooks/04_results
      - file: notebooks/05_released_models
      - file: notebooks/06_baseline_validation
  - caption: Using riskpred
    chapters:
      - file: notebooks/07_quick_runs
      - file: nuscenes
      - file: references
