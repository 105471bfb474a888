# The single copy of the table of contents (book/_toc.yml is a symlink here).
format: jb-book
root: intro
parts:
  - caption: The study
    chapters:
      - file: method
      - file: notebooks/01_data_analysis
  - caption: Using riskpred
    chapters:
      - file: nuscenes
      - file: references
