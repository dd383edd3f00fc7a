"""Tables and plots from results.json files and the paper's published numbers (to come)."""
