"""Runnable CPU baselines (`coquad run baseline`), adapters from other methods' native outputs
(`coquad adapt`), the exporters those methods are run through (`export`) and the report
(`report.leaderboard`). docs/BASELINES.md describes each."""
