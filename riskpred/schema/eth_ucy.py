"""What an ETH/UCY run's ``metrics.json`` holds: its history rules, the
metrics of each, and the published protocol's schedule."""
from __future__ import annotations

HISTORY_RULES = {"full_history": 7, "original_rule": 1}  # name -> min_history (steps before the current one)
PRIMARY_RULE = "full_history"
METRIC_KEYS = ("ml_ade", "ml_fde", "best_of_20_ade", "best_of_20_fde", "kde_nll")
PUBLISHED_EPOCHS = 100  # the Trajectron++ release trained every ETH/UCY model this long
