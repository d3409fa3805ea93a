"""The ``salientvo`` command."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from salientvo import __version__
from salientvo.cli import convert, demo, evaluate, run, score, selfcheck, synth, train
from salientvo.cli.runtime import EXIT_INPUT, EXIT_INTERRUPTED, CommandParser, tune_allocator


def build_parser() -> CommandParser:
    parser = CommandParser(
        prog="salientvo",
        description="Salient sparse visual odometry with pose-only supervision.",
    )
    parser.add_argument("--version", action="version", version=f"salientvo {__version__}")
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND")
    demo.add_parser(subparsers)
    selfcheck.add_parser(subparsers)
    synth.add_parser(subparsers)
    run.add_parser(subparsers)
    score.add_parser(subparsers)
    evaluate.add_parser(subparsers)
    train.add_parser(subparsers)
    convert.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return EXIT_INPUT
    tune_allocator()
    try:
        return int(args.handler(args))
    except KeyboardInterrupt:
        print("salientvo: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
