"""Runnable CPU baselines and adapters from other methods' native outputs (to come)."""
