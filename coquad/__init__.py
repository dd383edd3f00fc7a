"""coquad: the open toolkit for CoQuad-Ref (cooperative referring scene understanding).

The core package owns the on-disk formats, geometry, metrics, evaluation and the CLI. It imports
none of the other packages (sim_scenes, calibration, methods, baselines, leaderboard); the CLI
reaches them lazily.
"""

__version__ = "0.1.0"

DATASET_FORMAT = "coquad-dataset/1"
SUBMISSION_FORMAT = "coquad-submission/1"
RESULTS_FORMAT = "coquad-results/1"
