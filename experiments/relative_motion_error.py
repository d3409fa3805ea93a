"""Frame-to-frame motion errors in the camera's own frame, from eval folders.

    python experiments/relative_motion_error.py RESULTS [RESULTS ...]

RESULTS is a `salientvo eval` (or `experiments/weights_ate.py`) results folder. For every
sequence and trial, the estimate is associated with the ground truth (`salientvo eval`'s
code) and each relative motion ``T_prev⁻¹ · T_next`` between consecutive associated frames
is compared with the truth's, no alignment needed: the median rotation of the truth's step
(degrees), the median angle of the rotation error ``R_true⁻¹ R_est`` and its 90th
percentile, and the median angle between the two steps' translations in the camera frame
(degrees; scale free). A network that measures rotation has a rotation error well below the
step's rotation; one that leaves the motion to the motion model has about the same.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory


def _steps(trajectory: Trajectory) -> np.ndarray:
    """(N−1, 4, 4) relative motions between consecutive poses, in the earlier camera."""
    T = trajectory.T_world_cam.matrix().numpy()
    return np.linalg.inv(T[:-1]) @ T[1:]


def _angle_deg(R: np.ndarray) -> np.ndarray:
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def motion_errors(truth: Trajectory, estimate: Trajectory) -> dict[str, float]:
    association = absolute_trajectory_error(truth, estimate).association
    A = _steps(truth.subset(association.reference_index))
    B = _steps(estimate.subset(association.estimate_index))
    rotation_error = _angle_deg(np.swapaxes(A[:, :3, :3], 1, 2) @ B[:, :3, :3])
    ta, tb = A[:, :3, 3], B[:, :3, 3]
    norms = np.linalg.norm(ta, axis=1) * np.linalg.norm(tb, axis=1)
    moving = norms > 0
    cos = (ta * tb).sum(1)[moving] / norms[moving]
    return {
        "true_rotation_deg": float(np.median(_angle_deg(A[:, :3, :3]))),
        "rotation_error_deg": float(np.median(rotation_error)),
        "rotation_error_p90_deg": float(np.percentile(rotation_error, 90)),
        "direction_error_deg": float(np.degrees(np.median(np.arccos(np.clip(cos, -1, 1))))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, nargs="+")
    args = parser.parse_args()
    print(
        "| results | sequence | trial | step rotation (deg) | rotation error (deg) | "
        "p90 | translation direction error (deg) |"
    )
    print("|---|---|---|---|---|---|---|")
    for results in args.results:
        for truth_file in sorted(results.rglob("groundtruth.txt")):
            truth = Trajectory.load_tum(truth_file)
            for trial in sorted(truth_file.parent.glob("trial_*.txt")):
                if trial.stat().st_size == 0:
                    continue
                e = motion_errors(truth, Trajectory.load_tum(trial))
                print(
                    f"| {results} | {truth_file.parent.name} | {trial.stem} | "
                    f"{e['true_rotation_deg']:.2f} | {e['rotation_error_deg']:.2f} | "
                    f"{e['rotation_error_p90_deg']:.2f} | {e['direction_error_deg']:.1f} |"
                )


if __name__ == "__main__":
    main()
