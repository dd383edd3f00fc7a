"""CoRef-GS, the reference method of CoQuad-Ref (paper §III), on the CPU.

Stages (each a module with a `confs` dict and a `main()`): `mapping` (local semantic Gaussian maps),
`coarse` (cross-agent Sim(3) from two-view geometry), `refine` (rendering-based Sim(3) refinement,
L_CAA), and the query side (`parse`, `text_encoder`, `relevancy`, `association`, `relation_graph`).
`run` composes them into a submission.
"""

import os

# torch's OpenMP threads spin-wait by default; on two shared cores a descheduled spinning thread
# made each small op take ~10 ms instead of ~0.02 ms (measured, bench/rasterizer.py). Must be set
# before torch is first imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
