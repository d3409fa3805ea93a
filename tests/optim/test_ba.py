"""The weighted bundle adjustment: exact answers, a reference solver, gradients, robustness."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from salientvo.geometry.align import umeyama
from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges, reproject
from salientvo.optim.ba import TRAINING_BA_CONFIG, BAConfig, bundle_adjust
from salientvo.optim.synthetic import (
    SyntheticBAConfig,
    SyntheticBAProblem,
    make_synthetic_ba_problem,
    max_pose_error,
)

F64 = torch.float64


def solve(p: SyntheticBAProblem, config: BAConfig, **overrides):
    args = {
        "T_world_cam": p.T_world_cam_init,
        "inv_depth": p.inv_depth_init,
        "centres": p.centres,
        "intrinsics": p.intrinsics,
        "edges": p.edges,
        "targets": p.targets,
        "weights": p.weights,
        "free_poses": p.free_poses,
        "image_size": p.image_size,
        "config": config,
    }
    args.update(overrides)
    return bundle_adjust(**args)


def without_edges(p: SyntheticBAProblem, drop: torch.Tensor) -> SyntheticBAProblem:
    keep = ~drop
    e = p.edges
    return replace(
        p,
        edges=Edges(e.source[keep], e.target[keep], e.patch[keep]),
        targets=p.targets[keep],
        weights=p.weights[keep],
        outliers=p.outliers[keep],
    )


# ------------------------------------------------------------------------- exactness


def test_converges_exactly_to_the_truth_with_the_gauge_fixed_by_two_poses():
    cfg = SyntheticBAConfig(
        num_frames=8,
        patches_per_frame=64,
        pose_noise_m=0.05,
        pose_noise_deg=3.0,
        inv_depth_noise=0.3,
    )
    p = make_synthetic_ba_problem(cfg)
    assert len(p.edges) > 8 * 50
    start = max_pose_error(p.T_world_cam_true, p.T_world_cam_init)
    assert start.translation_m >= 0.049 and start.rotation_deg >= 2.99
    result = solve(p, BAConfig(iterations=20))
    err = max_pose_error(p.T_world_cam_true, result.T_world_cam)
    assert err.translation_m < 1e-6 and err.rotation_deg < 1e-6
    depth_err = (result.inv_depth - p.inv_depth_true)[p.observed].abs().max()
    assert depth_err < 1e-6
    assert result.status.ok and result.status.costs[-1] < 1e-12 < result.status.costs[0]


def test_with_one_fixed_pose_converges_to_the_truth_up_to_a_similarity():
    p = make_synthetic_ba_problem(SyntheticBAConfig(seed=3, fixed_frames=1))
    result = solve(p, BAConfig(iterations=30))
    assert result.status.costs[-1] < 1e-12
    S = umeyama(result.T_world_cam.translation, p.T_world_cam_true.translation)
    aligned = S.transform_se3(result.T_world_cam)
    err = max_pose_error(p.T_world_cam_true, aligned)
    assert err.translation_m < 1e-6 and err.rotation_deg < 1e-6
    # The scale is free but the first pose is not: the alignment has no rotation or shift
    # beyond what the scale about the fixed camera implies.
    torch.testing.assert_close(
        result.T_world_cam.data[0], p.T_world_cam_init.data[0], atol=0, rtol=0
    )


def test_fixed_poses_stay_bit_identical_and_a_window_is_respected():
    p = make_synthetic_ba_problem(SyntheticBAConfig(num_frames=8, fixed_frames=0))
    window = torch.zeros(8, dtype=torch.bool)
    window[3:6] = True
    result = solve(p, BAConfig(iterations=3), free_poses=window)
    assert torch.equal(result.T_world_cam.data[~window], p.T_world_cam_init.data[~window])
    assert not torch.equal(result.T_world_cam.data[window], p.T_world_cam_init.data[window])


def test_default_keeps_the_first_pose_fixed():
    p = make_synthetic_ba_problem(SyntheticBAConfig(fixed_frames=0))
    result = solve(p, BAConfig(iterations=2), free_poses=None)
    assert torch.equal(result.T_world_cam.data[0], p.T_world_cam_init.data[0])
    assert not torch.equal(result.T_world_cam.data[1], p.T_world_cam_init.data[1])


def test_depth_only_step_when_no_pose_is_free():
    p = make_synthetic_ba_problem(SyntheticBAConfig(pose_noise_m=0.0, pose_noise_deg=0.0))
    free = torch.zeros(len(p.free_poses), dtype=torch.bool)
    result = solve(p, BAConfig(iterations=10), free_poses=free)
    assert torch.equal(result.T_world_cam.data, p.T_world_cam_init.data)
    assert (result.inv_depth - p.inv_depth_true)[p.observed].abs().max() < 1e-9


def test_training_preset_damps_harder():
    assert TRAINING_BA_CONFIG.pose_damping == 10.0 and BAConfig().pose_damping == 1.0


# ---------------------------------------------------- the reference solver (scipy)


def numpy_residuals(
    p: SyntheticBAProblem, x: np.ndarray, sqrt_w: np.ndarray, axes: np.ndarray | None = None
) -> np.ndarray:
    """Weighted residuals written independently with 4×4 matrices and scipy's expm; with
    ``axes`` (E, 2, 2), each residual's components along the edge's two axes."""
    from scipy.linalg import expm

    free = np.nonzero(p.free_poses.numpy())[0]
    T0 = p.T_world_cam_init.matrix().numpy()
    T = T0.copy()
    for slot, i in enumerate(free):
        rho, phi = x[6 * slot : 6 * slot + 3], x[6 * slot + 3 : 6 * slot + 6]
        hat = np.zeros((4, 4))
        hat[:3, :3] = [[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]]
        hat[:3, 3] = rho
        T[i] = T0[i] @ expm(hat)
    d = x[6 * len(free) :]
    fx, fy, cx, cy = p.intrinsics.numpy()
    src, tgt, k = (t.numpy() for t in (p.edges.source, p.edges.target, p.edges.patch))
    uv = p.centres.numpy()[k]
    X = np.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy, np.ones(len(k))], 1) / d[k][:, None]
    Xw = np.einsum("eij,ej->ei", T[src][:, :3, :3], X) + T[src][:, :3, 3]
    Tinv = np.linalg.inv(T[tgt])
    Xc = np.einsum("eij,ej->ei", Tinv[:, :3, :3], Xw) + Tinv[:, :3, 3]
    proj = np.stack([fx * Xc[:, 0] / Xc[:, 2] + cx, fy * Xc[:, 1] / Xc[:, 2] + cy], 1)
    r = p.targets.numpy() - proj
    if axes is not None:
        r = np.einsum("eab,eb->ea", axes, r)
    return (sqrt_w * r).reshape(-1)


def assert_scipy_agrees(p: SyntheticBAProblem, ours, axes: torch.Tensor | None = None) -> None:
    """Our solution is scipy's least-squares minimum of the same (oriented) weighted cost."""
    from scipy.optimize import least_squares

    n_free = int(p.free_poses.sum())
    x0 = np.concatenate([np.zeros(6 * n_free), p.inv_depth_init.numpy()])
    sqrt_w = np.sqrt(p.weights.numpy())
    rows = None if axes is None else axes.numpy()
    ref = least_squares(
        lambda x: numpy_residuals(p, x, sqrt_w, rows),
        x0,
        jac="3-point",
        method="lm",
        x_scale="jac",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=2000,
    )
    # Same objective: ½ Σ w r² (ours) equals ½ ‖√w r‖² (scipy's cost) at the solutions.
    ours_cost = 0.5 * float((numpy_residuals(p, _as_tangent(p, ours), sqrt_w, rows) ** 2).sum())
    assert ours_cost == pytest.approx(ref.cost, rel=1e-9)
    d_ref = torch.as_tensor(ref.x[6 * n_free :])
    # Both solvers stop at the same minimum. scipy's 3-point differences have a truncation
    # error ~h² ≈ 1e-11, which bounds the agreement of the poses (seen: 3e-12 m, 4e-11°; the
    # bounds below leave a 25-100× margin). Inverse depths along weakly constrained
    # directions are less certain (the cost is flat there to 1e-15 relative): seen up to
    # 3e-9 relative, so their bound is 1e-7. The reference is Levenberg-Marquardt
    # (MINPACK), the same with any number of BLAS threads: scipy's trust-region method
    # stopped on its step-size test at a point that moved with them (4e-10 m, 7e-9
    # relative in inverse depth).
    obs = p.observed
    torch.testing.assert_close(ours.inv_depth[obs], d_ref[obs], rtol=1e-7, atol=0)
    T_ref = p.T_world_cam_init.retract(_tangent_from_scipy(p, ref.x))
    err = max_pose_error(T_ref, ours.T_world_cam)
    assert err.translation_m < 1e-10 and err.rotation_deg < 1e-9


def test_weighted_noisy_solution_equals_scipy_least_squares():
    cfg = SyntheticBAConfig(
        num_frames=6, patches_per_frame=20, target_noise_px=0.5, weight_min=0.1, seed=7
    )
    p = make_synthetic_ba_problem(cfg)
    ours = solve(p, BAConfig(iterations=40, pose_damping=1e-9))
    assert_scipy_agrees(p, ours)
    # The noise moves the minimum ~5 mm away from the truth, so a solver that merely found
    # the truth would fail.
    assert max_pose_error(p.T_world_cam_true, ours.T_world_cam).translation_m > 1e-3


def _tangent_from_scipy(p: SyntheticBAProblem, x: np.ndarray) -> torch.Tensor:
    xi = torch.zeros(len(p.free_poses), 6, dtype=F64)
    xi[p.free_poses] = torch.as_tensor(x[: 6 * int(p.free_poses.sum())]).reshape(-1, 6)
    return xi


def _as_tangent(p: SyntheticBAProblem, result) -> np.ndarray:
    delta = p.T_world_cam_init.inv().compose(result.T_world_cam).log()[p.free_poses]
    return np.concatenate([delta.reshape(-1).numpy(), result.inv_depth.numpy()])


def test_zero_weight_outliers_do_not_move_the_solution():
    cfg = SyntheticBAConfig(target_noise_px=0.3, weight_min=0.2, outlier_fraction=0.15, seed=5)
    p = make_synthetic_ba_problem(cfg)
    assert int(p.outliers.sum()) > 50
    with_outliers = solve(p, BAConfig(iterations=8))
    clean = solve(without_edges(p, p.outliers), BAConfig(iterations=8))
    torch.testing.assert_close(
        with_outliers.T_world_cam.data, clean.T_world_cam.data, atol=1e-12, rtol=0
    )
    torch.testing.assert_close(with_outliers.inv_depth, clean.inv_depth, atol=1e-12, rtol=0)


# -------------------------------------------------- Schur complement vs dense solve


def test_schur_step_equals_a_dense_solve_of_the_full_normal_equations():
    cfg = SyntheticBAConfig(
        num_frames=5, patches_per_frame=12, target_noise_px=1.0, weight_min=0.3, seed=11
    )
    p = make_synthetic_ba_problem(cfg)
    lam_pose, lam_depth = 1e-3, 1e-4
    config = BAConfig(
        iterations=1, pose_damping=lam_pose, pose_damping_relative=0.0, inv_depth_damping=lam_depth
    )
    ours = solve(p, config)

    e = p.edges
    rep = reproject(
        p.T_world_cam_init,
        p.intrinsics,
        p.centres[e.patch][:, None],
        p.inv_depth_init[e.patch],
        e.source,
        e.target,
        jacobians=True,
    )
    assert bool(rep.valid.all())
    free = torch.nonzero(p.free_poses).flatten().tolist()
    slot = {frame: s for s, frame in enumerate(free)}
    n, M, E = len(free), len(p.inv_depth_init), len(e)
    J = torch.zeros(E, 2, 6 * n + M, dtype=F64)
    for i in range(E):
        s, t, k = int(e.source[i]), int(e.target[i]), int(e.patch[i])
        if s in slot:
            J[i, :, 6 * slot[s] : 6 * slot[s] + 6] += rep.J_source[i, 0]
        if t in slot:
            J[i, :, 6 * slot[t] : 6 * slot[t] + 6] += rep.J_target[i, 0]
        J[i, :, 6 * n + k] = rep.J_inv_depth[i, 0]
    J = J.reshape(2 * E, -1)
    w = p.weights.reshape(-1)
    r = (p.targets - rep.coords[:, 0]).reshape(-1)
    H = J.T @ (w[:, None] * J) + torch.diag(
        torch.tensor([lam_pose] * 6 * n + [lam_depth] * M, dtype=F64)
    )
    step = torch.linalg.solve(H, J.T @ (w * r))
    expected_T = p.T_world_cam_init[free].retract(step[: 6 * n].reshape(n, 6))
    expected_d = p.inv_depth_init + step[6 * n :]
    torch.testing.assert_close(ours.T_world_cam.data[free], expected_T.data, atol=1e-9, rtol=0)
    torch.testing.assert_close(ours.inv_depth, expected_d, atol=1e-9, rtol=0)


def gradcheck_problem(weight_min: float) -> SyntheticBAProblem:
    """A problem small enough for gradcheck: 3 frames of 4 patches, noisy targets."""
    cfg = SyntheticBAConfig(
        num_frames=3,
        patches_per_frame=4,
        target_noise_px=0.5,
        weight_min=weight_min,
        image_size=(240, 320),
        intrinsics=(160.0, 160.0, 160.0, 120.0),
        seed=2,
    )
    return make_synthetic_ba_problem(cfg)


# ------------------------------------------------------------------ oriented weights


def random_axes(E: int, seed: int) -> torch.Tensor:
    """(E, 2, 2) rotations by random angles: rows e_0 = (cos θ, sin θ), e_1 = (-sin θ, cos θ)."""
    theta = 2 * np.pi * torch.rand(E, generator=torch.Generator().manual_seed(seed), dtype=F64)
    c, s = torch.cos(theta), torch.sin(theta)
    return torch.stack([torch.stack([c, s], 1), torch.stack([-s, c], 1)], 1)


def test_axes_on_the_image_axes_give_the_per_axis_solution_bit_for_bit():
    p = make_synthetic_ba_problem(SyntheticBAConfig(target_noise_px=0.5, weight_min=0.1, seed=3))
    eye = torch.eye(2, dtype=F64).expand(len(p.edges), 2, 2)
    plain = solve(p, BAConfig(iterations=4))
    oriented = solve(p, BAConfig(iterations=4), axes=eye)
    assert torch.equal(plain.T_world_cam.data, oriented.T_world_cam.data)
    assert torch.equal(plain.inv_depth, oriented.inv_depth)
    assert plain.status.costs == oriented.status.costs


def test_swapped_axes_with_swapped_weights_and_isotropic_weights_on_any_axes_agree():
    p = make_synthetic_ba_problem(SyntheticBAConfig(target_noise_px=0.5, weight_min=0.1, seed=4))
    E = len(p.edges)
    plain = solve(p, BAConfig(iterations=4))
    swap = torch.tensor([[0.0, 1.0], [1.0, 0.0]], dtype=F64).expand(E, 2, 2)
    swapped = solve(p, BAConfig(iterations=4), axes=swap, weights=p.weights.flip(1))
    torch.testing.assert_close(swapped.T_world_cam.data, plain.T_world_cam.data, atol=1e-12, rtol=0)
    torch.testing.assert_close(swapped.inv_depth, plain.inv_depth, atol=1e-12, rtol=0)
    iso = p.weights[:, :1].expand(E, 2)
    a = solve(p, BAConfig(iterations=4), weights=iso)
    b = solve(p, BAConfig(iterations=4), weights=iso, axes=random_axes(E, 0))
    torch.testing.assert_close(b.T_world_cam.data, a.T_world_cam.data, atol=1e-12, rtol=0)
    torch.testing.assert_close(b.inv_depth, a.inv_depth, atol=1e-12, rtol=0)


def test_errors_along_each_edges_zero_weight_axis_leave_the_truth_exact():
    """Every target is moved by up to 20 px along its own random direction (an image edge's
    aperture problem); zero weight along that direction and full weight across it is the
    exact problem again, while per-axis weights see the whole error."""
    p = make_synthetic_ba_problem(SyntheticBAConfig(seed=6))
    E = len(p.edges)
    axes = random_axes(E, 1)
    along = axes[:, 1]
    shift = 20.0 * (2 * torch.rand(E, 1, generator=torch.Generator().manual_seed(2)) - 1)
    targets = p.targets + shift.to(F64) * along
    weights = torch.tensor([1.0, 0.0], dtype=F64).expand(E, 2)
    result = solve(p, BAConfig(iterations=20), targets=targets, weights=weights, axes=axes)
    err = max_pose_error(p.T_world_cam_true, result.T_world_cam)
    assert err.translation_m < 1e-6 and err.rotation_deg < 1e-6
    assert (result.inv_depth - p.inv_depth_true)[p.observed].abs().max() < 1e-6
    assert result.status.costs[-1] < 1e-12
    per_axis = solve(p, BAConfig(iterations=20), targets=targets)
    assert max_pose_error(p.T_world_cam_true, per_axis.T_world_cam).translation_m > 1e-2


def test_oriented_weighted_solution_equals_scipy_least_squares():
    cfg = SyntheticBAConfig(
        num_frames=6, patches_per_frame=20, target_noise_px=0.5, weight_min=0.05, seed=8
    )
    p = make_synthetic_ba_problem(cfg)
    axes = random_axes(len(p.edges), 3)
    ours = solve(p, BAConfig(iterations=40, pose_damping=1e-9), axes=axes)
    assert_scipy_agrees(p, ours, axes)
    # the per-axis solution of the same weights is another minimum
    plain = solve(p, BAConfig(iterations=40, pose_damping=1e-9))
    assert max_pose_error(plain.T_world_cam, ours.T_world_cam).translation_m > 1e-5


def test_gradcheck_through_oriented_ba_steps_with_respect_to_targets_weights_and_axes():
    p = gradcheck_problem(weight_min=0.2)
    targets = p.targets.clone().requires_grad_(True)
    weights = p.weights.clone().requires_grad_(True)
    g = torch.Generator().manual_seed(0)
    theta = (2 * np.pi * torch.rand(len(p.edges), generator=g, dtype=F64)).requires_grad_(True)

    def run(t, w, th):
        c, s = torch.cos(th), torch.sin(th)
        axes = torch.stack([torch.stack([c, s], 1), torch.stack([-s, c], 1)], 1)
        out = solve(p, BAConfig(iterations=2), targets=t, weights=w, axes=axes)
        return out.T_world_cam.data[p.free_poses], out.inv_depth

    assert torch.autograd.gradcheck(run, (targets, weights, theta), eps=1e-6, atol=1e-5, rtol=1e-4)


def test_bad_axes_raise_or_are_masked():
    p = make_synthetic_ba_problem(SyntheticBAConfig(num_frames=3, patches_per_frame=4))
    E = len(p.edges)
    axes = random_axes(E, 5)
    with pytest.raises(ValueError, match=rf"axes must have shape \({E}, 2, 2\)"):
        solve(p, BAConfig(iterations=1), axes=axes[:-1])
    with pytest.raises(ValueError, match="orthonormal"):
        solve(p, BAConfig(iterations=1), axes=2 * axes)
    with pytest.raises(TypeError, match="share one dtype"):
        solve(p, BAConfig(iterations=1), axes=axes.float())
    nan_axes = axes.clone()
    nan_axes[1, 0, 0] = float("nan")
    result = solve(p, BAConfig(iterations=2), axes=nan_axes)
    assert result.status.edges_bad_input == 1
    bad = torch.zeros(E, dtype=torch.bool)
    bad[1] = True
    clean = solve(without_edges(p, bad), BAConfig(iterations=2), axes=axes[~bad])
    torch.testing.assert_close(result.T_world_cam.data, clean.T_world_cam.data, atol=1e-12, rtol=0)


# -------------------------------------------------------------------------- gradients


def test_gradcheck_through_ba_steps_with_respect_to_targets_and_weights():
    p = gradcheck_problem(weight_min=0.5)
    targets = p.targets.clone().requires_grad_(True)
    weights = p.weights.clone().requires_grad_(True)

    def run(t, w):
        out = solve(p, BAConfig(iterations=2), targets=t, weights=w)
        return out.T_world_cam.data[p.free_poses], out.inv_depth

    assert torch.autograd.gradcheck(run, (targets, weights), eps=1e-6, atol=1e-5, rtol=1e-4)


# ------------------------------------------------------------------------- robustness


def test_nan_inf_and_negative_inputs_are_masked_and_reported():
    p = make_synthetic_ba_problem(SyntheticBAConfig(target_noise_px=0.2, seed=9))
    bad = torch.zeros(len(p.edges), dtype=torch.bool)
    bad[[3, 50, 51, 400, 777]] = True
    targets, weights = p.targets.clone(), p.weights.clone()
    targets[3, 0] = float("nan")
    targets[50, 1] = float("inf")
    weights[51, 0] = float("nan")
    weights[400, 1] = float("inf")
    weights[777, 0] = -1.0
    result = solve(p, BAConfig(iterations=4), targets=targets, weights=weights)
    assert result.status.edges_bad_input == 5
    assert bool(
        torch.isfinite(result.T_world_cam.data).all() & torch.isfinite(result.inv_depth).all()
    )
    clean = solve(without_edges(p, bad), BAConfig(iterations=4))
    torch.testing.assert_close(result.T_world_cam.data, clean.T_world_cam.data, atol=1e-12, rtol=0)


def test_edges_behind_the_camera_are_masked_and_an_unseen_pose_does_not_move():
    p = make_synthetic_ba_problem(SyntheticBAConfig(num_frames=6, seed=4))
    # An extra free camera 100 m ahead: every point is behind it.
    far = p.T_world_cam_init[-1:].compose(
        SE3.exp(torch.tensor([[0.0, 0.0, 100.0, 0, 0, 0]], dtype=F64))
    )
    T = SE3(torch.cat([p.T_world_cam_init.data, far.data]))
    extra = torch.arange(0, len(p.inv_depth_init), 7)
    frame_of = torch.div(torch.arange(len(p.inv_depth_init)), 64, rounding_mode="floor")
    edges = Edges(
        torch.cat([p.edges.source, frame_of[extra]]),
        torch.cat([p.edges.target, torch.full_like(extra, 6)]),
        torch.cat([p.edges.patch, extra]),
    )
    targets = torch.cat([p.targets, torch.full((len(extra), 2), 100.0, dtype=F64)])
    weights = torch.cat([p.weights, torch.ones(len(extra), 2, dtype=F64)])
    free = torch.cat([p.free_poses, torch.tensor([True])])
    result = solve(
        p,
        BAConfig(iterations=3),
        T_world_cam=T,
        edges=edges,
        targets=targets,
        weights=weights,
        free_poses=free,
    )
    assert result.status.edges_behind_camera == len(extra)
    assert torch.equal(result.T_world_cam.data[6], T.data[6])
    reference = solve(p, BAConfig(iterations=3))
    torch.testing.assert_close(
        result.T_world_cam.data[:6], reference.T_world_cam.data, atol=1e-12, rtol=0
    )


def test_singular_system_gets_more_damping_instead_of_a_crash():
    p = make_synthetic_ba_problem(SyntheticBAConfig(seed=1))
    config = BAConfig(iterations=2, pose_damping=0.0, pose_damping_relative=0.0)
    result = solve(p, config, weights=torch.zeros_like(p.weights))
    assert result.status.damping_increases >= 1 and not result.status.ok
    assert any("damping raised" in m for m in result.status.messages)
    assert torch.equal(result.T_world_cam.data, p.T_world_cam_init.data)


def test_overflowing_system_skips_the_step_and_keeps_the_poses():
    p = make_synthetic_ba_problem(SyntheticBAConfig(seed=1, dtype=torch.float32))
    result = solve(p, BAConfig(iterations=2), weights=torch.full_like(p.weights, 1e38))
    assert result.status.steps_skipped == 2 and result.status.steps_taken == 0
    assert any("non-finite normal equations" in m for m in result.status.messages)
    assert torch.equal(result.T_world_cam.data, p.T_world_cam_init.data)
    assert torch.equal(result.inv_depth, p.inv_depth_init)


def test_large_residuals_are_gated():
    p = make_synthetic_ba_problem(SyntheticBAConfig(seed=6))
    targets = p.targets.clone()
    targets[:10] += 500.0  # far beyond the residual bound
    result = solve(p, BAConfig(iterations=10), targets=targets)
    assert result.status.edges_outliers >= 10
    err = max_pose_error(p.T_world_cam_true, result.T_world_cam)
    assert err.translation_m < 1e-6


# ------------------------------------------------------------------------ determinism


def test_bit_identical_results_for_the_same_input_on_cpu():
    cfg = SyntheticBAConfig(
        num_frames=10,
        patches_per_frame=96,
        edge_window=5,
        dtype=torch.float32,
        target_noise_px=0.5,
        weight_min=0.2,
        seed=12,
    )
    p = make_synthetic_ba_problem(cfg)
    a = solve(p, BAConfig(iterations=3))
    b = solve(p, BAConfig(iterations=3))
    assert torch.equal(a.T_world_cam.data, b.T_world_cam.data)
    assert torch.equal(a.inv_depth, b.inv_depth)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_runs_under_deterministic_algorithms_and_matches_cpu():
    cfg = SyntheticBAConfig(
        num_frames=10, patches_per_frame=96, edge_window=5, dtype=torch.float32, seed=12
    )
    p = make_synthetic_ba_problem(cfg)
    cuda = torch.device("cuda")
    moved = {
        "T_world_cam": p.T_world_cam_init.to(cuda),
        "inv_depth": p.inv_depth_init.to(cuda),
        "centres": p.centres.to(cuda),
        "intrinsics": p.intrinsics.to(cuda),
        "edges": Edges(p.edges.source.to(cuda), p.edges.target.to(cuda), p.edges.patch.to(cuda)),
        "targets": p.targets.to(cuda),
        "weights": p.weights.to(cuda),
        "free_poses": p.free_poses.to(cuda),
    }
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    try:
        a = solve(p, BAConfig(iterations=3), **moved)
        b = solve(p, BAConfig(iterations=3), **moved)
    finally:
        torch.use_deterministic_algorithms(previous)
    assert torch.equal(a.T_world_cam.data, b.T_world_cam.data)
    cpu = solve(p, BAConfig(iterations=3))
    torch.testing.assert_close(a.T_world_cam.data.cpu(), cpu.T_world_cam.data, atol=1e-4, rtol=0)


# ------------------------------------------------------------------------- bad input


def test_bad_inputs_raise_errors_that_name_the_argument():
    p = make_synthetic_ba_problem(SyntheticBAConfig(num_frames=3, patches_per_frame=4))
    E = len(p.edges)
    cases = [
        ({"targets": p.targets[:-1]}, ValueError, rf"targets must have shape \({E}, 2\)"),
        ({"weights": p.weights[:, :1]}, ValueError, "weights must have shape"),
        ({"centres": p.centres[:-1]}, ValueError, "centres must have shape"),
        ({"inv_depth": p.inv_depth_init[:, None]}, ValueError, r"inv_depth must have shape \(M,\)"),
        (
            {"free_poses": p.free_poses[:-1]},
            ValueError,
            "free_poses must be a bool tensor of shape",
        ),
        ({"targets": p.targets.float()}, TypeError, "share one dtype"),
        (
            {"intrinsics": torch.tensor([0.0, 320.0, 320.0, 240.0], dtype=F64)},
            ValueError,
            "focal lengths",
        ),
        (
            {"edges": Edges(p.edges.source, p.edges.target + 5, p.edges.patch)},
            ValueError,
            "edges.target has indices",
        ),
        (
            {"T_world_cam": SE3(p.T_world_cam_init.data * float("nan"))},
            ValueError,
            "T_world_cam contains non-finite",
        ),
    ]
    for overrides, error, message in cases:
        with pytest.raises(error, match=message):
            solve(p, BAConfig(iterations=1), **overrides)
    with pytest.raises(ValueError, match="iterations must be >= 0"):
        BAConfig(iterations=-1)
