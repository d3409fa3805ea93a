"""Summarise training run folders (metrics.csv): steps, wall time, loss at the start and
the end (means over the first and last 10 % of steps), validation ATE.

    python benchmarks/training_summary.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path


def _mean(rows: list[dict[str, str]], key: str) -> float:
    values = [float(r[key]) for r in rows if r.get(key) not in (None, "", "nan")]
    values = [v for v in values if math.isfinite(v)]
    return sum(values) / len(values) if values else math.nan


def summarise(run: Path) -> str:
    with (run / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    n = len(rows)
    tenth = max(n // 10, 1)
    seconds = sum(float(r["seconds"]) for r in rows)
    line = (
        f"| {run} | {n} | {seconds / 60:.1f} min | {_mean(rows[:tenth], 'loss'):.3f} → "
        f"{_mean(rows[-tenth:], 'loss'):.3f} |"
    )
    val = [(r["step"], r["val_ate"]) for r in rows if r.get("val_ate") not in (None, "")]
    line += " " + (", ".join(f"{int(s) + 1}: {float(v):.3f}" for s, v in val) or "–") + " |"
    switch = next((r["step"] for r in rows if r.get("umeyama_scale") == "1"), None)
    line += f" {int(switch) + 1 if switch is not None else '–'} |"
    return line


COLUMNS = (
    "run",
    "steps",
    "wall time",
    "loss (first → last 10 %)",
    "val ATE (m) by step",
    "Umeyama from step",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run folders with a metrics.csv")
    args = parser.parse_args()
    print("| " + " | ".join(COLUMNS) + " |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        print(summarise(run))


if __name__ == "__main__":
    main()
