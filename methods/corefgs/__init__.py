"""CoRef-GS, the reference method of CoQuad-Ref (paper §III), on the CPU.

Stages (each a module with a `confs` dict and a `main()`): `mapping` (local semantic Gaussian maps),
`coarse` (cross-agent Sim(3) from two-view geometry), `refine` (rendering-based Sim(3) refinement,
L_CAA), and the query side (`referring`, with `parse`, `text_encoder`, `visual`, `relevancy`,
`association`, `relation_graph`). `run.main` composes them into a submission; `visual_train` and
`relation_train` train the learned parts. The commands are in `cli` (docs/METHOD.md).
"""

import os

# torch's OpenMP threads spin-wait by default; on two shared cores a descheduled spinning thread
# made each small op take ~10 ms instead of ~0.02 ms (measured, bench/rasterizer.py). Must be set
# before torch is first imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
