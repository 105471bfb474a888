"""The files a run writes, as every layer above reads them: the per-example
result table (``results``), a run folder's records (``runs``: its place in a
study, its training log and segments, how two configs differ) and the ETH/UCY
metrics (``eth_ucy``). Nothing here trains, evaluates or draws."""
