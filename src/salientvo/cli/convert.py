"""``salientvo convert --from dpvo CHECKPOINT --out FILE``: another project's weights → a
salientvo weights file.

``--from dpvo``: DPVO's checkpoint (``dpvo.pth``, a pickled state dict of its network, keys
perhaps prefixed ``module.``) becomes a safetensors file of the ``paper`` network with
DPVO's conventions recorded in its architecture (input range, feature grid, pooled
correlation level), DPVO's training size (640×480) and the checkpoint's SHA-256. The
checkpoint is read with ``torch.load(weights_only=True)`` only: a pickle holding anything
but tensors and plain containers is refused, and nothing else ever reads a pickle (the
odometry reads the converted file). Every key and shape is checked, DPVO's 4 unused
``update.lmbda.*`` tensors are dropped. Then run it with the ``dpvo`` preset:

    salientvo convert --from dpvo dpvo.pth --out dpvo.safetensors
    salientvo run --weights dpvo.safetensors --preset dpvo --images FRAMES \
        --calib calib.txt --out traj.txt

The key mapping and what still differs from DPVO: docs/dpvo.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from salientvo.cli.runtime import EXIT_OK, input_error, output_path_problem
from salientvo.nn.dpvo_checkpoint import CheckpointError, ConversionReport, convert_dpvo_checkpoint

PROG = "salientvo convert"
#: the formats ``--from`` takes
SOURCES = ("dpvo",)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "convert",
        help="convert another project's weights (DPVO's checkpoint) into a salientvo weights file",
        description=__doc__,
    )
    p.add_argument(
        "--from",
        dest="source_format",
        required=True,
        choices=SOURCES,
        help="the checkpoint's project",
    )
    p.add_argument("checkpoint", type=Path, help="the checkpoint (DPVO: dpvo.pth)")
    p.add_argument(
        "--out", required=True, type=Path, help="the weights file to write (.safetensors)"
    )
    p.set_defaults(handler=main)


def _error(message: str) -> int:
    return input_error(PROG, message)


def _summary(report: ConversionReport) -> list[str]:
    source = report.checkpoint
    prefix = " (keys prefixed 'module.')" if source.parallel_prefix else ""
    dropped = (
        f"; {len(source.dropped_keys)} unused legacy tensors (update.lmbda.*) dropped"
        if source.dropped_keys
        else ""
    )
    return [
        f"read {report.checkpoint_path}: {source.tensors_in_file} tensors, "
        f"{source.values_in_file:,} values{prefix}{dropped}",
        f"wrote {report.output}: {report.tensors_written} tensors, {report.values_written:,} "
        "values, the paper network with DPVO's conventions, training size 640x480",
        f"source SHA-256 {source.sha256}",
        f"run it with: salientvo run --weights {report.output} --preset dpvo ...",
    ]


def main(args: argparse.Namespace) -> int:
    problem = output_path_problem(args.out)
    if problem is not None:
        return _error(f"--out {problem}")
    try:
        report = convert_dpvo_checkpoint(args.checkpoint, args.out)
    except CheckpointError as exc:
        return _error(str(exc))
    for line in _summary(report):
        print(line)
    return EXIT_OK
