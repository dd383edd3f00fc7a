"""CoRef-GS, the reference method (to come)."""
