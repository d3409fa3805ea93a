"""``salientvo train`` with the experimental recipes of experiments/recipes.py as well.

    python experiments/train_experimental.py pose --recipe small-disturbed --data DATA \\
        --init PRETRAINED --out RUN

Every option is ``salientvo train``'s (``--help``).
"""

from __future__ import annotations

import argparse
import sys

from recipes import EXPERIMENTAL_RECIPES
from salientvo.cli import train
from salientvo.train.recipes import RECIPES


def main() -> int:
    parser = argparse.ArgumentParser(prog="train_experimental.py", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    train.add_parser(commands, recipes={**RECIPES, **EXPERIMENTAL_RECIPES})
    args = parser.parse_args(["train", *sys.argv[1:]])
    return args.handler(args)


if __name__ == "__main__":
    raise SystemExit(main())
