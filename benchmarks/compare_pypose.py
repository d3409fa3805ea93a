"""Compare salientvo's Lie groups with pypose: speed (float32, CPU) and float64 accuracy.

pypose is not a dependency of salientvo; install it beside it to run this script:

    pip install pypose packaging && python benchmarks/compare_pypose.py
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from salientvo.geometry.lie import SE3

REPEATS = 50


def microseconds(f: Callable[[], object]) -> float:
    f()
    tic = time.perf_counter()
    for _ in range(REPEATS):
        f()
    return (time.perf_counter() - tic) / REPEATS * 1e6


def speed(pp, n: int) -> None:
    xi = torch.randn(n, 6)
    ours, theirs = SE3.exp(xi), pp.se3(xi).Exp()
    rows = {
        "exp": (lambda: SE3.exp(xi), lambda: pp.se3(xi).Exp()),
        "compose(T, T^-1)": (lambda: ours * ours.inv(), lambda: theirs * theirs.Inv()),
        "log": (ours.log, theirs.Log),
    }
    for name, (a, b) in rows.items():
        print(f"| {name} | {n} | {microseconds(a):.0f} | {microseconds(b):.0f} |")


def accuracy(pp, angle: float) -> None:
    xi = torch.randn(1000, 6, dtype=torch.float64)
    xi[:, 3:] = torch.nn.functional.normalize(xi[:, 3:], dim=-1) * angle
    ours = (SE3.exp(xi).log() - xi).abs().max().item()
    theirs = (pp.se3(xi).Exp().Log().tensor() - xi).abs().max().item()
    print(f"| {angle:g} | {ours:.1e} | {theirs:.1e} |")


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    try:
        import pypose as pp
    except ImportError as exc:
        raise SystemExit(f"pypose is needed for this comparison: {exc}") from None
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, pypose {pp.__version__}, {torch.get_num_threads()} threads")
    print("| op | batch | salientvo µs | pypose µs |\n|---|---|---|---|")
    for n in (100, 6000):
        speed(pp, n)
    print("\n| angle (rad) | max abs error of log(exp(xi)), salientvo | pypose |\n|---|---|---|")
    for angle in (1e-9, 1e-4, 3.1):
        accuracy(pp, angle)


if __name__ == "__main__":
    main()
