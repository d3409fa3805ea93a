"""``salientvo selfcheck``: build and solve a synthetic bundle-adjustment problem.

Checks the installation end to end on the geometry and optimisation layers: a scene with
known poses and depths, a perturbed start, the weighted BA, and the error left after it.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import torch

from salientvo.optim.ba import BAConfig, bundle_adjust
from salientvo.optim.synthetic import SyntheticBAConfig, make_synthetic_ba_problem, max_pose_error

#: the self-check passes when the float64 solution is this close to the truth
PASS_TRANSLATION_M = 1e-6
PASS_ROTATION_DEG = 1e-5
SELFCHECK_ITERATIONS = 15


@dataclass(frozen=True)
class SelfCheckReport:
    num_frames: int
    num_patches: int
    num_edges: int
    initial_translation_m: float
    initial_rotation_deg: float
    final_translation_m: float
    final_rotation_deg: float
    final_inv_depth_error: float
    seconds: float

    @property
    def passed(self) -> bool:
        return (
            self.final_translation_m < PASS_TRANSLATION_M
            and self.final_rotation_deg < PASS_ROTATION_DEG
        )


def run_selfcheck(seed: int = 0, iterations: int = SELFCHECK_ITERATIONS) -> SelfCheckReport:
    problem = make_synthetic_ba_problem(SyntheticBAConfig(seed=seed, dtype=torch.float64))
    start = max_pose_error(problem.T_world_cam_true, problem.T_world_cam_init)
    tic = time.perf_counter()
    result = bundle_adjust(
        problem.T_world_cam_init,
        problem.inv_depth_init,
        problem.centres,
        problem.intrinsics,
        problem.edges,
        problem.targets,
        problem.weights,
        free_poses=problem.free_poses,
        image_size=problem.image_size,
        config=BAConfig(iterations=iterations),
    )
    seconds = time.perf_counter() - tic
    end = max_pose_error(problem.T_world_cam_true, result.T_world_cam)
    observed = problem.observed
    depth_err = (result.inv_depth - problem.inv_depth_true)[observed].abs().max()
    return SelfCheckReport(
        num_frames=problem.T_world_cam_true.shape[0],
        num_patches=problem.inv_depth_true.shape[0],
        num_edges=len(problem.edges),
        initial_translation_m=start.translation_m,
        initial_rotation_deg=start.rotation_deg,
        final_translation_m=end.translation_m,
        final_rotation_deg=end.rotation_deg,
        final_inv_depth_error=float(depth_err),
        seconds=seconds,
    )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "selfcheck",
        help="solve a synthetic bundle-adjustment problem and report its error",
        description=__doc__,
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the synthetic scene")
    parser.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    report = run_selfcheck(seed=args.seed)
    r = report
    print(
        f"synthetic BA problem: {r.num_frames} frames, {r.num_patches} patches, "
        f"{r.num_edges} edges (float64, first 2 poses fixed)"
    )
    print(
        f"  start : pose error {r.initial_translation_m * 100:.2f} cm, "
        f"{r.initial_rotation_deg:.2f} deg; inverse depths off by 30 %"
    )
    print(
        f"  solved: pose error {r.final_translation_m:.2e} m, {r.final_rotation_deg:.2e} deg; "
        f"inverse-depth error {r.final_inv_depth_error:.2e}"
    )
    print(f"  ({SELFCHECK_ITERATIONS} Gauss-Newton iterations in {r.seconds * 1000:.0f} ms)")
    print("selfcheck " + ("PASSED" if report.passed else "FAILED"))
    return 0 if report.passed else 1
