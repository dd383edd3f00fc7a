"""The runnable CPU baselines (`coquad run baseline`; registry `baselines.registry.BASELINES`),
described in docs/BASELINES.md §1.

    run_baseline("icp", "data", "subs/icp", init="subs/corefgs_coarse") -> BaselineRun
"""

from baselines.run import BaselineRun, run_baseline

__all__ = ["BaselineRun", "run_baseline"]
