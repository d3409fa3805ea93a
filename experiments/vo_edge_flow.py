"""A network's flow on the odometry's own edges, against the rendered truth.

    python experiments/vo_edge_flow.py [WEIGHTS ...] [--root DIR]
        [--sequences NAME ...] [--updates-per-frame N] [--patch-lifetime N] [--image-margin PX]
        [--intervene none|true-delta|true-gate|true-visibility|true-delta-visibility]
        [--out out/vo_edge_flow]

For each weights file ("shipped" or no argument: the shipped CPU model) the odometry (CPU
preset) runs over each sequence with its predictor wrapped by
:class:`salientvo.eval.edge_flow.EdgeAudit`: every request is answered by the network as
usual and also compared with the true reprojection (rendered depth, true poses). Printed
per weights: by the residual an edge has before an update, the share of edges there, the
median residual before and after the network's δ, the median |δ| and the mean confidence;
then edges that were already within 1 px, by age (the how-many-th update of the edge).
Sequences: ``--root`` (TartanAir layout with depth), else the synthetic tuning set
rendered here (experiments/_common.py); ``--sequences`` keeps only those names.
Also printed: the odometry's ATE per sequence (Sim(3)-aligned). ``--updates-per-frame``,
``--patch-lifetime`` and ``--image-margin`` (the BA's ``image_margin_px``: edges reprojected
further outside the 1/4-resolution image are left out) change those settings of the CPU
preset.

``--intervene`` is a diagnostic: what the odometry receives is partly replaced by the truth
(the table still shows the network's own answers). ``true-delta``: on every visible edge
δ is the true correction, the network's confidence kept: how good the odometry would be
with this confidence and perfect flow. ``true-gate``: the network's δ, but confidence 0
wherever that δ leaves the edge more than GATE_PX (1 px) from the truth (or it is not visible):
how good it would be with this flow and a perfect judge of it. ``true-visibility``: the
network's answers, confidence 0 only where the patch's point is not visible in the target
frame; ``true-delta-visibility``: both (true δ, hidden edges at confidence 0).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from _common import cpu_preset_graph
from salientvo.eval.edge_flow import INTERVENTIONS, audit_edges
from salientvo.eval.tuning import benchmark_sequences
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="*", default=["shipped"])
    parser.add_argument("--root", type=Path, default=None)
    parser.add_argument("--sequences", nargs="*", default=None, help="names to keep")
    parser.add_argument("--updates-per-frame", type=int, default=CPU_PRESET.updates_per_frame)
    parser.add_argument(
        "--patch-lifetime",
        type=int,
        default=CPU_PRESET.patch_lifetime,
        help="frames a patch gets edges to (the CPU preset's by default)",
    )
    parser.add_argument("--image-margin", type=float, default=CPU_PRESET.ba.image_margin_px)
    parser.add_argument("--intervene", choices=sorted(INTERVENTIONS), default="none")
    parser.add_argument("--out", type=Path, default=Path("out/vo_edge_flow"))
    args = parser.parse_args()
    torch.manual_seed(0)
    sequences = benchmark_sequences(args.root, args.out / "tuning")
    if args.sequences:
        sequences = [s for s in sequences if s.name in set(args.sequences)]
        if not sequences:
            parser.error(f"none of {args.sequences} found")
    config = cpu_preset_graph(
        args.patch_lifetime, args.image_margin, updates_per_frame=args.updates_per_frame
    )
    names = ", ".join(s.name for s in sequences)
    for weights in args.weights:
        file = None if weights == "shipped" else weights
        predictor = build_odometry(config, file).odometry.predictor
        result = audit_edges(predictor, sequences, config, INTERVENTIONS[args.intervene])
        print(
            f"\n{weights} ({config.updates_per_frame} update(s) per frame, patch lifetime "
            f"{config.patch_lifetime}, image margin {config.ba.image_margin_px:g} px, "
            f"intervention {args.intervene}; {names})\n"
        )
        print(result.summary.table())
        ates = ", ".join(f"{name} {ate:.3f}" for name, ate in result.ate_m.items())
        print(f"\nATE (m): {ates}", flush=True)


if __name__ == "__main__":
    main()
