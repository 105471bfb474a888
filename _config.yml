# The single copy of the book configuration (book/_config.yml is a symlink here).
title: "riskpred: risk-aware trajectory prediction"
author: riskpred developers
copyright: "2026"
only_build_toc_files: true
exclude_patterns: ["_build", "**.ipynb_checkpoints", "**.running.ipynb", "**.failed.ipynb"]

execute:
  # Notebooks are executed by papermill (riskpred book) before the build;
  # the book publishes those executed copies as they are.
  execute_notebooks: "off"

sphinx:
  # riskpred.book.sphinx: each inline script of a page once (Sphinx 7.4 writes sphinx-thebe's twice)
  extra_extensions: ["riskpred.book.sphinx"]
  config:
    html_show_copyright: false
    # the colour mode of a first visit (the theme leaves it empty and logs a console error)
    html_context: {default_mode: "light"}
    suppress_warnings: ["mystnb.unknown_mime_type"]

