"""Sliced evaluation, Tables I-IV and Figures 1-3 from per-example result tables."""
from riskpred.report.bootstrap import BootstrapConfig, BootstrapResult, paired_bootstrap
from riskpred.report.slices import (
    SliceConfig, binned_difference, location_category, map_bin_difference, paired_difference, per_example,
    slice_masks,
)
from riskpred.report.tables import TABLE_SPECS, PaperTable, build_paper_tables, build_table, to_html, to_markdown

__all__ = [
    "BootstrapConfig", "BootstrapResult", "paired_bootstrap", "SliceConfig", "binned_difference",
    "location_category", "map_bin_difference", "paired_difference", "per_example", "slice_masks",
    "TABLE_SPECS", "PaperTable", "build_paper_tables", "build_table", "to_html", "to_markdown",
]
