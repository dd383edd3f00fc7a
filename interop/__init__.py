"""To and from other tools: the COLMAP / nerfstudio exporter (`coquad export`), the query-view
order it shares with the mask adapters (`interop.query_views`), and the adapters of published
methods' native outputs (`coquad adapt`, registry `interop.adapters.ADAPTERS`). docs/BASELINES.md §2."""
