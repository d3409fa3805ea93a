"""Trajectory accuracy metrics: absolute trajectory error (ATE) and relative pose error (RPE).

Semantics follow evo (``evo_ape`` / ``evo_rpe`` with the translation part), so figures
are comparable with published tables; the tests check equality with evo itself.

* Association: each pose of the trajectory with fewer poses is matched with the pose of
  the other whose timestamp is nearest, if within ``max_diff`` seconds (ties go to the
  earlier); poses without a match are dropped.
* ATE: the estimate is aligned to the ground truth (``sim3`` for monocular VO, as the
  paper's tables), then the errors are the distances between corresponding positions.
* RPE: for pose pairs ``(i, i + delta)`` (consecutive, non-overlapping pairs unless
  ``all_pairs``), the error pose is ``(G_i⁻¹ G_j)⁻¹ (P_i⁻¹ P_j)``; reported are the norms of
  its translation (metres) and its rotation angle (degrees), after the same alignment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from salientvo.geometry.align import Alignment, align_positions
from salientvo.geometry.lie import SE3, Sim3, so3_log_quat
from salientvo.geometry.trajectory import Trajectory

#: evo's default maximum timestamp difference for association (seconds)
DEFAULT_MAX_DIFF_S = 0.01


class AssociationError(ValueError):
    """No (or too few) poses of the two trajectories could be matched in time."""


@dataclass(frozen=True)
class Association:
    reference_index: torch.Tensor  # (K,) indices into the reference trajectory
    estimate_index: torch.Tensor  # (K,) indices into the estimate

    def __len__(self) -> int:
        return self.reference_index.shape[0]


def _match_nearest(
    short: np.ndarray, long: np.ndarray, max_diff: float
) -> tuple[np.ndarray, np.ndarray]:
    """For each stamp of ``short``, the index of the nearest stamp of ``long`` within max_diff."""
    order = np.argsort(long, kind="stable")
    sorted_long = long[order]
    right = np.clip(np.searchsorted(sorted_long, short, side="right"), 0, len(long) - 1)
    left = right - 1
    diff_right = sorted_long[right] - short
    diff_left = np.where(left >= 0, short - sorted_long[np.maximum(left, 0)], np.inf)
    # Same rule as evo: the right neighbour only if strictly closer, else the left one.
    take_right = (diff_right <= max_diff) & (diff_right < diff_left)
    take_left = ~take_right & (diff_left <= max_diff) & (diff_left <= diff_right)
    in_range = (short >= sorted_long[0] - max_diff) & (short <= sorted_long[-1] + max_diff)
    keep = in_range & (take_right | take_left)
    best = np.where(take_right, right, left)
    return np.nonzero(keep)[0], order[best[keep]]


def associate(
    reference: Trajectory, estimate: Trajectory, max_diff: float = DEFAULT_MAX_DIFF_S
) -> Association:
    """Match poses of two trajectories by timestamp (see the module docstring)."""
    if max_diff < 0:
        raise ValueError(f"max_diff must be non-negative, got {max_diff}")
    if len(reference) == 0 or len(estimate) == 0:
        raise AssociationError("cannot associate an empty trajectory")
    ref_ts = reference.timestamps.numpy()
    est_ts = estimate.timestamps.numpy()
    if len(estimate) <= len(reference):
        est_idx, ref_idx = _match_nearest(est_ts, ref_ts, max_diff)
    else:
        ref_idx, est_idx = _match_nearest(ref_ts, est_ts, max_diff)
    if len(ref_idx) == 0:
        raise AssociationError(
            f"no timestamps of the two trajectories are within {max_diff} s of each other "
            f"(reference {ref_ts[0]:.3f}…{ref_ts[-1]:.3f} s, "
            f"estimate {est_ts[0]:.3f}…{est_ts[-1]:.3f} s)"
        )
    return Association(
        torch.as_tensor(ref_idx, dtype=torch.long), torch.as_tensor(est_idx, dtype=torch.long)
    )


@dataclass(frozen=True)
class ErrorStatistics:
    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float

    @staticmethod
    def of(errors: torch.Tensor) -> ErrorStatistics:
        e = errors.to(torch.float64)
        return ErrorStatistics(
            rmse=float(torch.sqrt((e * e).mean())),
            mean=float(e.mean()),
            median=float(np.median(e.numpy())),
            std=float(e.std(unbiased=False)),
            min=float(e.min()),
            max=float(e.max()),
        )


@dataclass(frozen=True)
class ATEResult:
    translation: ErrorStatistics  # metres
    errors: torch.Tensor  # (K,) per matched pose
    alignment: Sim3  # applied to the estimate
    association: Association
    mode: Alignment


@dataclass(frozen=True)
class RPEResult:
    translation: ErrorStatistics  # metres
    rotation_deg: ErrorStatistics
    delta: int
    alignment: Sim3
    association: Association
    mode: Alignment


def _aligned_pairs(
    reference: Trajectory, estimate: Trajectory, align: Alignment | str, max_diff: float
) -> tuple[Trajectory, Trajectory, Sim3, Association, Alignment]:
    mode = Alignment(align)
    assoc = associate(reference, estimate, max_diff)
    ref = reference.subset(assoc.reference_index)
    est = estimate.subset(assoc.estimate_index)
    S = align_positions(est.positions, ref.positions, mode)
    est = Trajectory(est.timestamps, S.transform_se3(est.T_world_cam))
    return ref, est, S, assoc, mode


def absolute_trajectory_error(
    reference: Trajectory,
    estimate: Trajectory,
    align: Alignment | str = Alignment.SIM3,
    max_diff: float = DEFAULT_MAX_DIFF_S,
) -> ATEResult:
    ref, est, S, assoc, mode = _aligned_pairs(reference, estimate, align, max_diff)
    errors = (ref.positions - est.positions).norm(dim=-1)
    return ATEResult(ErrorStatistics.of(errors), errors, S, assoc, mode)


def relative_pose_error(
    reference: Trajectory,
    estimate: Trajectory,
    delta: int = 1,
    align: Alignment | str = Alignment.SIM3,
    max_diff: float = DEFAULT_MAX_DIFF_S,
    all_pairs: bool = False,
) -> RPEResult:
    if delta < 1:
        raise ValueError(f"delta must be a positive number of frames, got {delta}")
    ref, est, S, assoc, mode = _aligned_pairs(reference, estimate, align, max_diff)
    n = len(ref)
    first = torch.arange(0, n - delta) if all_pairs else torch.arange(0, n, delta)[:-1]
    if first.numel() == 0:
        raise AssociationError(f"only {n} matched poses: too few for RPE with delta {delta}")
    second = first + delta
    G, P = ref.T_world_cam, est.T_world_cam
    rel_gt = G[first].inv().compose(G[second])
    rel_est = P[first].inv().compose(P[second])
    err = rel_gt.inv().compose(rel_est)
    angle = so3_log_quat(err.quaternion).norm(dim=-1) * (180.0 / math.pi)
    return RPEResult(
        translation=ErrorStatistics.of(err.translation.norm(dim=-1)),
        rotation_deg=ErrorStatistics.of(angle),
        delta=delta,
        alignment=S,
        association=assoc,
        mode=mode,
    )


@dataclass(frozen=True)
class WindowRotation:
    #: mean rotation error (degrees) over all frame pairs ``window`` apart
    error_deg: float
    #: the reference's own mean rotation over as many frames: the error of an estimate
    #: that never turns
    motion_deg: float


def rotation_over_window(
    reference: Trajectory, estimate: Trajectory, window: int
) -> WindowRotation:
    """The estimate's rotation error over ``window`` frames, beside the reference's own
    rotation over as many; rotations do not depend on a global alignment, so none is
    applied."""
    error = relative_pose_error(reference, estimate, window, "none", all_pairs=True)
    still = Trajectory(reference.timestamps, SE3.identity(len(reference), dtype=torch.float64))
    motion = relative_pose_error(reference, still, window, "none", all_pairs=True)
    return WindowRotation(error_deg=error.rotation_deg.mean, motion_deg=motion.rotation_deg.mean)
