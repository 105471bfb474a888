"""Sliced evaluation, Tables I-IV and Figures 1-3 from per-example result tables."""
from riskpred.report.bootstrap import BootstrapConfig, BootstrapResult, paired_bootstrap
from riskpred.report.paper_reference import paper_differences, paper_tables, reference_frame
from riskpred.report.slices import (
    SliceConfig,
    binned_difference,
    location_category,
    map_bin_difference,
    paired_difference,
    per_example,
    slice_masks,
)
from riskpred.report.tables import (
    TABLE_SPECS,
    PaperTable,
    build_paper_tables,
    build_table,
    tables_html,
    tables_markdown,
    to_html,
    to_markdown,
)

__all__ = [
    "BootstrapConfig", "BootstrapResult", "paired_bootstrap", "SliceConfig", "binned_difference",
    "location_category", "map_bin_difference", "paired_difference", "per_example", "slice_masks",
    "TABLE_SPECS", "PaperTable", "build_paper_tables", "build_table", "tables_html", "tables_markdown", "to_html",
    "to_markdown",
    "paper_differences", "paper_tables", "reference_frame",
]
from riskpred.report.validation import (  # noqa: E402  the baseline-validation chapter (06)
    EthUcyRun,
    derivative_comparison,
    epochs_comparison,
    load_runs,
    longest_runs,
    plot_epoch_losses,
    released_comparison,
    runs_table,
    target_counts,
    target_summary,
    wide_validation_table,
)

__all__ += ["EthUcyRun", "derivative_comparison", "epochs_comparison", "load_runs", "longest_runs",
            "plot_epoch_losses", "released_comparison", "runs_table", "target_counts", "target_summary",
            "wide_validation_table"]
