"""`coquad run corefgs ...` and `coquad train corefgs ...` (forwarded here by coquad.cli)."""

from __future__ import annotations

import sys

from coquad.cli import Parser
from coquad.errors import CoquadError


def run_main(argv: list[str]) -> int:
    from methods.corefgs import coarse, mapping, refine
    from methods.corefgs.run import STAGES, RunConfig, main

    p = Parser(prog="coquad run corefgs",
                description="CoRef-GS on a dataset: local Gaussian maps per agent, coarse Sim(3) from cross-agent "
                            "two-view geometry, rendering refinement (L_CAA); writes a submission with T_B_to_A "
                            "per scene and the maps (maps/<scene>/<agent>.npz|.ply) for reuse.")
    p.add_argument("dataset", help="dataset root (format 1)")
    p.add_argument("--out", required=True, help="submission folder to write (must not hold a submission.json)")
    p.add_argument("--scenes", help="comma-separated scene keys, e.g. sim/S1,sim/S3 (default: all)")
    p.add_argument("--stage", choices=STAGES, default="full", help="coarse: two-view geometry only; full: + refinement")
    p.add_argument("--mapping-conf", choices=sorted(mapping.confs), default=mapping.DEFAULT_CONF)
    p.add_argument("--coarse-conf", choices=sorted(coarse.confs), default=coarse.DEFAULT_CONF)
    p.add_argument("--refine-conf", choices=sorted(refine.confs), default=refine.DEFAULT_CONF)
    p.add_argument("--fast", action="store_true", help="the fast mapping and refinement settings (for a quick look)")
    p.add_argument("--no-maps", action="store_true", help="do not save the maps (stage coarse then builds none)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    a = p.parse_args(argv)
    scenes = [s.strip() for s in a.scenes.split(",") if s.strip()] if a.scenes else None
    cfg = RunConfig(stage=a.stage, mapping="fast" if a.fast else a.mapping_conf, coarse=a.coarse_conf,
                    refine="fast" if a.fast else a.refine_conf, save_maps=not a.no_maps)
    return main(a.dataset, a.out, scenes, cfg, progress=not a.quiet)


def train_main(argv: list[str]) -> int:
    p = Parser(prog="coquad train corefgs",
                description="Train CoRef-GS's learned parts (visual head, relation GNN) on the train split.")
    p.add_argument("--data", required=True, help="dataset root holding the train split (T01–T13)")
    p.parse_args(argv)
    raise CoquadError("training the referring parts is not implemented yet (issue: CoRef-GS 2/2); "
                      "registration needs no training")


if __name__ == "__main__":
    sys.exit(run_main(sys.argv[1:]))
