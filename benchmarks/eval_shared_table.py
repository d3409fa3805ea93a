"""One markdown table of the results folders written by ``benchmarks/eval_shared.sh``.

    python benchmarks/eval_shared_table.py OUT_DIR

Reads ``OUT_DIR/<method>/<name>/results.json`` (every method and sequence found) and
prints a row per sequence and method: ATE mean and median (m, Sim(3)), RPE (m), trials
that succeeded, fraction of frames posed, runtime per frame.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HEADER = (
    "| sequence | method | ATE mean (m) | ATE median (m) | RPE (m) | trials ok | posed | ms/frame |"
)
LIMIT_MARK = "‡"


def _metres(value: float | None, mark: str = "") -> str:
    return "×" if value is None else f"{value:.3f}{mark}"


def rows(out: Path) -> list[str]:
    lines = []
    for path in sorted(out.glob("*/*/results.json"), key=lambda p: (p.parent.name, p.parts)):
        method = path.parent.parent.name
        for r in json.loads(path.read_text())["sequences"]:
            mark = LIMIT_MARK if r.get("coincident_limit") else ""
            rpe = "–" if r.get("ground_truth") == "positions" else _metres(r["rpe_m"])
            cells = [
                path.parent.name,
                method,
                _metres(r["ate_mean_m"], mark),
                _metres(r["ate_median_m"], mark),
                rpe,
                r["trials_ok"],
                f"{r['posed']:.0%}",
                f"{r['ms_per_frame']:.1f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the OUT_DIR of benchmarks/eval_shared.sh")
    out = parser.parse_args(argv).out
    found = rows(out)
    if not found:
        print(f"eval_shared_table.py: no results.json under {out}/*/*/", file=sys.stderr)
        return 2
    print("\n".join([HEADER, "|---|---|---|---|---|---|---|---|", *found]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
