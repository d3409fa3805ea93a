import math

import pytest
import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import (
    Edges,
    patch_offsets,
    relative_pose,
    reproject,
    reproject_patches,
)
from tests.geometry.test_lie import random_se3_tangent

F64 = torch.float64
FX, FY, CX, CY = 320.0, 300.0, 320.0, 240.0
K = torch.tensor([FX, FY, CX, CY], dtype=F64)


def pose(t=(0.0, 0.0, 0.0), phi=(0.0, 0.0, 0.0)) -> SE3:
    """Camera-to-world pose with translation t and rotation Exp(phi)."""
    q = SE3.exp(torch.tensor([0.0, 0.0, 0.0, *phi], dtype=F64)).quaternion
    return SE3(torch.cat([torch.tensor(t, dtype=F64), q]))


def two_frames(T_j: SE3) -> SE3:
    return SE3(torch.stack([pose().data, T_j.data]))


def one_pixel(u: float, v: float, inv_depth: float, T_j: SE3):
    """Reproject pixel (u, v) of frame 0 (at the origin) with the inverse depth into frame 1."""
    return reproject(
        two_frames(T_j),
        K,
        torch.tensor([[[u, v]]], dtype=F64),
        torch.tensor([inv_depth], dtype=F64),
        torch.tensor([0]),
        torch.tensor([1]),
    )


# ------------------------------------------------------------ the convention, by hand


def test_camera_moved_forward_keeps_the_axis_point_and_halves_its_depth():
    # Camera j is 1 m ahead along the optical axis (camera-to-world translation +z). A point
    # 2 m ahead of camera i is 1 m ahead of camera j: same pixel, depth ratio 1/2.
    rep = one_pixel(CX, CY, 0.5, pose(t=(0.0, 0.0, 1.0)))
    torch.testing.assert_close(rep.coords[0, 0], torch.tensor([CX, CY], dtype=F64))
    assert float(rep.depth_ratio[0, 0]) == pytest.approx(0.5)
    assert bool(rep.valid[0, 0])


def test_camera_moved_forward_pushes_off_axis_points_outwards():
    # Pixel u = cx + fx/2 at depth 2 is the point x = 1 m, z = 2 m. From 1 m closer it is at
    # x = 1, z = 1: u = cx + fx. Likewise v = cy - fy/4 at depth 2 (y = -0.5) goes to
    # v = cy - fy/2.
    rep = one_pixel(CX + FX / 2, CY - FY / 4, 0.5, pose(t=(0.0, 0.0, 1.0)))
    torch.testing.assert_close(rep.coords[0, 0], torch.tensor([CX + FX, CY - FY / 2], dtype=F64))


def test_camera_moved_right_shifts_points_left():
    # Camera j 1 m to the right (+x): the axis point at depth 2 is at x = -1 m, z = 2 m in
    # camera j, so u = cx - fx/2. An inverted pose would give cx + fx/2.
    rep = one_pixel(CX, CY, 0.5, pose(t=(1.0, 0.0, 0.0)))
    torch.testing.assert_close(rep.coords[0, 0], torch.tensor([CX - FX / 2, CY], dtype=F64))


def test_camera_turned_right_sees_a_distant_point_to_the_left():
    # Camera j yawed by θ about its y axis (x towards z): a point at infinity on camera i's
    # axis (inverse depth 0) has direction R_y(-θ)(0, 0, 1) = (-sin θ, 0, cos θ) in camera j,
    # so u = cx - fx tan θ, wherever camera j is.
    theta = math.atan(0.5)
    rep = one_pixel(CX, CY, 0.0, pose(t=(3.0, -1.0, 2.0), phi=(0.0, theta, 0.0)))
    torch.testing.assert_close(rep.coords[0, 0], torch.tensor([CX - FX * 0.5, CY], dtype=F64))


def test_relative_pose_is_target_from_source():
    T = SE3.exp(random_se3_tangent(2, seed=3))
    T_10 = relative_pose(T, torch.tensor([0]), torch.tensor([1]))
    expected = torch.linalg.inv(T.matrix()[1]) @ T.matrix()[0]
    torch.testing.assert_close(T_10.matrix()[0], expected, atol=1e-12, rtol=0)


def test_points_behind_or_too_close_are_invalid_with_zero_jacobians():
    # Camera j 3 m ahead: the point at depth 2 is behind it.
    T = two_frames(pose(t=(0.0, 0.0, 3.0)))
    rep = reproject(
        T,
        K,
        torch.tensor([[[CX, CY]], [[CX, CY]]], dtype=F64),
        torch.tensor([0.5, 0.1], dtype=F64),
        torch.tensor([0, 0]),
        torch.tensor([1, 1]),
        jacobians=True,
    )
    # depth 2 → behind (ratio -0.5); depth 10 → 7 m ahead of j (ratio 0.7)
    assert rep.valid[:, 0].tolist() == [False, True]
    assert float(rep.depth_ratio[0, 0]) == pytest.approx(-0.5)
    assert bool(
        (rep.J_source[0] == 0).all()
        & (rep.J_target[0] == 0).all()
        & (rep.J_inv_depth[0] == 0).all()
    )
    assert bool(torch.isfinite(rep.coords).all())


# ------------------------------------------------------------------------ Jacobians


def random_graph(num_frames=5, num_edges=200, pixels=9, seed=0, max_angle=3.0):
    g = torch.Generator().manual_seed(seed)
    T = SE3.exp(
        random_se3_tangent(num_frames, seed=seed, max_angle=max_angle)
        * torch.tensor([0.3] * 3 + [1.0] * 3, dtype=F64)
    )
    source = torch.randint(0, num_frames, (num_edges,), generator=g)
    target = torch.randint(0, num_frames, (num_edges,), generator=g)
    uv = torch.rand(num_edges, pixels, 2, generator=g, dtype=F64) * torch.tensor(
        [640.0, 480.0], dtype=F64
    )
    d = 0.05 + torch.rand(num_edges, generator=g, dtype=F64)
    return T, uv, d, source, target


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reprojection_jacobians_match_central_differences(seed):
    # Large rotations (up to 3 rad between frames) included; only valid points are compared.
    T, uv, d, src, tgt = random_graph(seed=seed)
    rep = reproject(T, K, uv, d, src, tgt, jacobians=True)
    valid = rep.valid & (rep.depth_ratio > 0.3)
    assert int(valid.sum()) > 200
    h = 1e-6
    E = len(src)

    def coords_with(delta_source=None, delta_target=None, delta_d=0.0):
        # Perturb each edge's frames independently: build per-edge 2-frame problems.
        T_s = T[src] if delta_source is None else T[src].retract(delta_source)
        T_t = T[tgt] if delta_target is None else T[tgt].retract(delta_target)
        pair = SE3(torch.stack([T_s.data, T_t.data], dim=1).reshape(-1, 7))
        zeros = torch.arange(E) * 2
        return reproject(pair, K, uv, d + delta_d, zeros, zeros + 1).coords

    for name, J in (("source", rep.J_source), ("target", rep.J_target)):
        for axis in range(6):
            step = torch.zeros(E, 6, dtype=F64)
            step[:, axis] = h
            plus = coords_with(**{f"delta_{name}": step})
            minus = coords_with(**{f"delta_{name}": -step})
            numeric = (plus - minus) / (2 * h)
            analytic = J[..., axis]
            err = (numeric - analytic)[valid].norm() / numeric[valid].norm()
            assert err < 1e-6, f"d coords / d {name} pose axis {axis}: relative error {err:.2e}"
    numeric = (coords_with(delta_d=h) - coords_with(delta_d=-h)) / (2 * h)
    err = (numeric - rep.J_inv_depth)[valid].norm() / numeric[valid].norm()
    assert err < 1e-6


def test_self_edges_map_pixels_to_themselves():
    T, uv, d, src, _ = random_graph(seed=4)
    rep = reproject(T, K, uv, d, src, src, jacobians=True)
    torch.testing.assert_close(rep.coords, uv, atol=1e-9, rtol=0)
    # The same pose enters twice with opposite signs: the summed pose Jacobian vanishes.
    torch.testing.assert_close(
        rep.J_source + rep.J_target, torch.zeros_like(rep.J_source), atol=1e-9, rtol=0
    )


def test_all_pairs_and_per_edge_relative_poses_agree():
    # With more edges than frame pairs the relative poses are computed per pair and
    # gathered; with few edges, per edge. Both must give the same numbers.
    T, uv, d, src, tgt = random_graph(num_frames=3, num_edges=40, seed=5)
    many = reproject(T, K, uv, d, src, tgt, jacobians=True)
    few = [
        reproject(T, K, uv[i : i + 1], d[i : i + 1], src[i : i + 1], tgt[i : i + 1], jacobians=True)
        for i in range(4)
    ]
    for i, r in enumerate(few):
        torch.testing.assert_close(r.coords[0], many.coords[i], atol=1e-12, rtol=0)
        torch.testing.assert_close(r.J_source[0], many.J_source[i], atol=1e-9, rtol=0)


# --------------------------------------------------------------------------- patches


def test_patch_offsets_are_row_major():
    off = patch_offsets(1, F64)
    assert off.tolist() == [
        [-1, -1],
        [0, -1],
        [1, -1],
        [-1, 0],
        [0, 0],
        [1, 0],
        [-1, 1],
        [0, 1],
        [1, 1],
    ]


def test_patch_reprojection_covers_every_pixel_of_the_patch():
    T = two_frames(pose(t=(1.0, 0.0, 0.0)))
    centres = torch.tensor([[100.0, 50.0]], dtype=F64)
    edges = Edges(torch.tensor([0, 0]), torch.tensor([0, 1]), torch.tensor([0, 0]))
    rep = reproject_patches(T, K, centres, torch.tensor([0.5], dtype=F64), edges, radius=1)
    assert rep.coords.shape == (2, 9, 2)
    torch.testing.assert_close(rep.coords[0], centres + patch_offsets(1, F64))
    # A fronto-parallel patch under a pure sideways translation shifts rigidly by fx·t·d.
    torch.testing.assert_close(
        rep.coords[1], centres + patch_offsets(1, F64) - torch.tensor([FX * 0.5, 0.0], dtype=F64)
    )


def test_bad_inputs_raise_clear_errors():
    T = two_frames(pose())
    uv = torch.zeros(3, 1, 2, dtype=F64)
    with pytest.raises(ValueError, match="source and target must have shape"):
        reproject(T, K, uv, torch.ones(3, dtype=F64), torch.tensor([0, 1]), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="inv_depth must have shape"):
        reproject(
            T, K, uv, torch.ones(2, dtype=F64), torch.tensor([0, 1, 1]), torch.tensor([0, 1, 0])
        )
    with pytest.raises(ValueError, match="intrinsics must have shape"):
        reproject(
            T,
            K.expand(3, 4),
            uv,
            torch.ones(3, dtype=F64),
            torch.tensor([0, 1, 1]),
            torch.tensor([0, 1, 0]),
        )
    with pytest.raises(ValueError, match="focal lengths"):
        reproject(
            T, -K, uv, torch.ones(3, dtype=F64), torch.tensor([0, 1, 1]), torch.tensor([0, 1, 0])
        )
    with pytest.raises(
        ValueError, match=r"edges\.source, edges\.target and edges\.patch must have the same length"
    ):
        Edges(torch.tensor([0, 1]), torch.tensor([0]), torch.tensor([0, 0]))
    with pytest.raises(ValueError, match=r"edges.patch has indices in \[5, 5\], outside \[0, 1\)"):
        reproject_patches(
            T,
            K,
            torch.zeros(1, 2, dtype=F64),
            torch.ones(1, dtype=F64),
            Edges(torch.tensor([0]), torch.tensor([1]), torch.tensor([5])),
            radius=1,
        )
