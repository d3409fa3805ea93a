"""Weighted bundle adjustment over camera poses and patch inverse depths (paper §III-C).

Solves ``T*, d* = argmin Σ_(i,j,k)∈E ‖P̂_k^ij − P̃_k^ij(T, d)‖²_Σ`` where ``P̂`` are the target
pixels predicted by the network, ``P̃`` the reprojection of the centre of patch k of frame
i into frame j, and ``Σ`` (E, 2) per-edge, per-axis weights (inverse variances): on the
image axes, or, where ``axes`` are given, on each edge's own pair of orthonormal
directions, ``‖r‖²_Σ = Σ_a w_a (e_a · r)²`` (an oriented information matrix
``Rᵀ diag(w) R``, R's rows e_a: e.g. full weight across an image edge and little along it).

Method: Gauss-Newton with Levenberg-Marquardt damping. The inverse depths, one per patch,
have a diagonal block in the normal equations and are eliminated by the Schur complement;
the reduced 6n×6n pose system is damped (``pose_damping + pose_damping_relative ·
diag``) and solved by Cholesky. Poses are updated on the right,
``T_world_cam ← T_world_cam · Exp(dx)`` (see :mod:`salientvo.geometry.reprojection`).

Gauge: a monocular problem is invariant to a similarity transform of the world (7 DoF:
pose and scale). Only the poses marked free in ``free_poses`` move; by default every pose
but the first is free, as in DPVO. One fixed pose removes the rigid 6 DoF; the remaining
scale direction has an exactly zero gradient (the cost is scale invariant) and the pose
damping keeps the step out of it. Fixing two poses (or, in the odometry's sliding window,
the older keyframes that share patches with the free ones) fixes the scale as well.

Everything is ordinary differentiable PyTorch: gradients flow from the returned poses and
depths back to ``targets`` and ``weights`` (and the initial state), as training needs.
Accumulation uses ``scatter_add_``, which is sequential and so deterministic on the CPU, and
deterministic on CUDA under ``torch.use_deterministic_algorithms(True)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import MIN_DEPTH_RATIO, Edges, reproject

POSE_DOF = 6


@dataclass(frozen=True)
class BAConfig:
    """Settings of :func:`bundle_adjust`; the defaults are DPVO's inference settings."""

    iterations: int = 2
    # Added to the diagonal of the reduced pose system: absolute, and relative to it.
    pose_damping: float = 1.0
    pose_damping_relative: float = 1e-4
    # Added to each patch's inverse-depth information before elimination.
    inv_depth_damping: float = 1e-4
    inv_depth_min: float = 1e-3
    inv_depth_max: float = 10.0
    # Edges whose residual exceeds this, or whose reprojection falls further than the
    # margin outside the target image, are left out of the step (outlier gating).
    max_residual_px: float = 128.0
    image_margin_px: float = 64.0
    min_depth_ratio: float = MIN_DEPTH_RATIO
    # On a failed Cholesky factorisation the pose damping is multiplied by this factor, up
    # to this many times, before the step is skipped.
    damping_retries: int = 3
    damping_retry_factor: float = 100.0

    def __post_init__(self) -> None:
        if self.iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {self.iterations}")
        if not 0 < self.inv_depth_min < self.inv_depth_max:
            raise ValueError("need 0 < inv_depth_min < inv_depth_max")
        for name in (
            "pose_damping",
            "pose_damping_relative",
            "inv_depth_damping",
            "image_margin_px",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative")


#: largest deviation of an edge's ``axes`` from orthonormal rows (|R Rᵀ - I|, elementwise)
AXES_TOLERANCE = 1e-4

#: DPVO trains with a stronger pose damping than it runs with.
TRAINING_BA_CONFIG = replace(BAConfig(), pose_damping=10.0)


@dataclass(frozen=True)
class BAStatus:
    """What happened in one :func:`bundle_adjust` call (plain Python values)."""

    iterations: int
    steps_taken: int
    steps_skipped: int
    damping_increases: int
    num_edges: int
    #: edges whose target or weight was NaN, inf or negative, or whose axes were not
    #: finite: given zero weight
    edges_bad_input: int
    #: at the last linearisation: behind or too close to the target camera
    edges_behind_camera: int
    #: at the last linearisation: residual above the bound or reprojection outside the image
    edges_outliers: int
    #: weighted cost ½ Σ w r² at each linearisation
    costs: tuple[float, ...] = ()
    messages: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        """True when every step was taken without extra damping."""
        return self.steps_skipped == 0 and self.damping_increases == 0


@dataclass(frozen=True)
class BAResult:
    T_world_cam: SE3
    inv_depth: torch.Tensor
    status: BAStatus


@dataclass(frozen=True)
class _Linearization:
    residuals: torch.Tensor  # (E, 2)
    weights: torch.Tensor  # (E, 2), zero for masked edges
    J_source: torch.Tensor  # (E, 2, 6)
    J_target: torch.Tensor  # (E, 2, 6)
    J_inv_depth: torch.Tensor  # (E, 2)
    behind: torch.Tensor  # (E,) bool
    outlier: torch.Tensor  # (E,) bool


@dataclass(frozen=True)
class _NormalEquations:
    B: torch.Tensor  # (6n, 6n) pose block
    E: torch.Tensor  # (6n, M) pose / inverse-depth block
    C: torch.Tensor  # (M,) inverse-depth diagonal
    v: torch.Tensor  # (6n,) pose gradient side
    w: torch.Tensor  # (M,) inverse-depth gradient side


def _image_bounds(
    intrinsics: torch.Tensor,
    target: torch.Tensor,
    image_size: tuple[int, int] | None,
    margin: float,
) -> tuple[torch.Tensor | float, ...]:
    if image_size is not None:
        height, width = image_size
        return -margin, -margin, width + margin, height + margin
    # Without an image size, take the principal point as the image centre (as DPVO does).
    K = intrinsics if intrinsics.ndim == 2 else intrinsics[None]
    cx = K[:, 2][target] if K.shape[0] > 1 else K[0, 2]
    cy = K[:, 3][target] if K.shape[0] > 1 else K[0, 3]
    return -margin, -margin, 2 * cx + margin, 2 * cy + margin


def _linearize(
    T_world_cam: SE3,
    inv_depth: torch.Tensor,
    centres: torch.Tensor,
    intrinsics: torch.Tensor,
    edges: Edges,
    targets: torch.Tensor,
    weights: torch.Tensor,
    axes: torch.Tensor | None,
    image_size: tuple[int, int] | None,
    config: BAConfig,
) -> _Linearization:
    """Residuals, weights and Jacobians of every edge at the current estimate, gated;
    with ``axes`` (E, 2, 2) the residual rows are those along each edge's axes."""
    rep = reproject(
        T_world_cam,
        intrinsics,
        centres[edges.patch][:, None, :],
        inv_depth[edges.patch],
        edges.source,
        edges.target,
        jacobians=True,
        min_depth_ratio=config.min_depth_ratio,
    )
    coords = rep.coords[:, 0]
    residuals = targets - coords
    x0, y0, x1, y1 = _image_bounds(intrinsics, edges.target, image_size, config.image_margin_px)
    inside = (coords[:, 0] > x0) & (coords[:, 1] > y0) & (coords[:, 0] < x1) & (coords[:, 1] < y1)
    behind = ~rep.valid[:, 0]
    outlier = ~behind & ((residuals.norm(dim=-1) >= config.max_residual_px) | ~inside)
    keep = ~(behind | outlier)
    J_source, J_target, J_inv_depth = rep.J_source[:, 0], rep.J_target[:, 0], rep.J_inv_depth[:, 0]
    if axes is not None:
        # The gates above use the residual's norm, the same on any orthonormal axes.
        residuals = (axes @ residuals[:, :, None])[:, :, 0]
        J_source, J_target = axes @ J_source, axes @ J_target
        J_inv_depth = (axes @ J_inv_depth[:, :, None])[:, :, 0]
    return _Linearization(
        residuals=torch.where(keep[:, None], residuals, torch.zeros_like(residuals)),
        weights=weights * keep[:, None],
        J_source=J_source,
        J_target=J_target,
        J_inv_depth=J_inv_depth,
        behind=behind,
        outlier=outlier,
    )


def _accumulate(
    lin: _Linearization, edges: Edges, free_index: torch.Tensor, n: int, M: int
) -> _NormalEquations:
    """Sum the per-edge blocks into the normal equations of the free poses and all patches.

    Per-edge quantities are laid out edge-last, (…, E), so that the products are long
    contiguous element-wise operations and each block is scattered along its last axis.
    Blocks belonging to a fixed pose are routed to a spare slot that is then dropped.
    """
    D = POSE_DOF
    E_count = len(edges)
    w = lin.weights.T.contiguous()  # (2, E)
    r = lin.residuals.T.contiguous()
    Js = lin.J_source.permute(1, 2, 0).contiguous()  # (2, 6, E)
    Jt = lin.J_target.permute(1, 2, 0).contiguous()
    Jd = lin.J_inv_depth.T.contiguous()  # (2, E)
    wJs, wJt, wJd = w[:, None] * Js, w[:, None] * Jt, w * Jd

    def outer(wA: torch.Tensor, A: torch.Tensor) -> torch.Tensor:
        """Σ over the two residual rows of wAᵀ A, per edge: (6, 6, E) flattened to (36, E)."""
        return (wA[0, :, None] * A[0, None] + wA[1, :, None] * A[1, None]).reshape(D * D, E_count)

    a = free_index[edges.source]
    b = free_index[edges.target]
    k = edges.patch
    a_ok, b_ok = a >= 0, b >= 0
    dtype, device = w.dtype, w.device

    def scatter(slots: int, parts: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        """Σ of (C, E) sources into (C, slots); ``scatter_add_`` is sequential along E on the
        CPU and deterministic on CUDA under ``torch.use_deterministic_algorithms(True)``."""
        out = torch.zeros(parts[0][1].shape[0], slots, dtype=dtype, device=device)
        for index, source in parts:
            out.scatter_add_(1, index[None].expand_as(source), source)
        return out

    spare = n * n
    # Diagonal pose blocks, and the (source, target) off-diagonal block; its transpose, the
    # (target, source) block, is added after the scatter.
    diag = scatter(
        spare + 1,
        [
            (torch.where(a_ok, a * n + a, spare), outer(wJs, Js)),
            (torch.where(b_ok, b * n + b, spare), outer(wJt, Jt)),
        ],
    )
    off = scatter(spare + 1, [(torch.where(a_ok & b_ok, a * n + b, spare), outer(wJs, Jt))])

    def dense(blocks: torch.Tensor) -> torch.Tensor:
        return blocks[:, :spare].reshape(D, D, n, n).permute(2, 0, 3, 1).reshape(n * D, n * D)

    off_dense = dense(off)
    B = dense(diag) + off_dense + off_dense.T

    g_s = (wJs * r[:, None]).sum(0)  # (6, E)
    g_t = (wJt * r[:, None]).sum(0)
    v = scatter(n + 1, [(torch.where(a_ok, a, n), g_s), (torch.where(b_ok, b, n), g_t)])
    v = v[:, :n].T.reshape(n * D)

    spare_e = n * M
    e_s = (wJs * Jd[:, None]).sum(0)  # (6, E)
    e_t = (wJt * Jd[:, None]).sum(0)
    E = scatter(
        spare_e + 1,
        [
            (torch.where(a_ok, a * M + k, spare_e), e_s),
            (torch.where(b_ok, b * M + k, spare_e), e_t),
        ],
    )
    E = E[:, :spare_e].reshape(D, n, M).permute(1, 0, 2).reshape(n * D, M)

    depth_terms = torch.stack([(wJd * Jd).sum(0), (wJd * r).sum(0)])  # (2, E)
    C, wd = scatter(M, [(k, depth_terms)])
    return _NormalEquations(B=B, E=E, C=C, v=v, w=wd)


@dataclass(frozen=True)
class _Step:
    dx: torch.Tensor | None  # (n, 6); None when the step is skipped
    dz: torch.Tensor | None  # (M,)
    damping_increases: int
    message: str | None


def _solve(eqs: _NormalEquations, n: int, config: BAConfig) -> _Step:
    Q = 1.0 / (eqs.C + config.inv_depth_damping)
    if n == 0:
        dz = Q * eqs.w
        ok = bool(torch.isfinite(dz).all())
        return _Step(None, dz if ok else None, 0, None if ok else "non-finite depth step")

    EQ = eqs.E * Q
    S = eqs.B - EQ @ eqs.E.T
    y = eqs.v - EQ @ eqs.w
    if not bool(torch.isfinite(S).all() & torch.isfinite(y).all()):
        return _Step(None, None, 0, "non-finite normal equations: step skipped")

    diag = torch.diagonal(S)
    eye = torch.eye(S.shape[0], dtype=S.dtype, device=S.device)
    damping = config.pose_damping
    for attempt in range(config.damping_retries + 1):
        damped = S + eye * (damping + config.pose_damping_relative * diag)
        L, info = torch.linalg.cholesky_ex(damped)
        if int(info) == 0:
            dx = torch.cholesky_solve(y[:, None], L)[:, 0]
            dz = Q * (eqs.w - eqs.E.T @ dx)
            if bool(torch.isfinite(dx).all() & torch.isfinite(dz).all()):
                message = None if attempt == 0 else f"pose damping raised to {damping:g}"
                return _Step(dx.reshape(n, POSE_DOF), dz, attempt, message)
        damping = max(damping, 1e-6) * config.damping_retry_factor
    return _Step(None, None, config.damping_retries, "system not positive definite: step skipped")


def _check_inputs(
    T_world_cam: SE3,
    inv_depth: torch.Tensor,
    centres: torch.Tensor,
    intrinsics: torch.Tensor,
    edges: Edges,
    targets: torch.Tensor,
    weights: torch.Tensor,
    free_poses: torch.Tensor,
    axes: torch.Tensor | None,
) -> None:
    if len(T_world_cam.shape) != 1:
        raise ValueError(
            f"T_world_cam must hold a 1-D batch of N poses, got {tuple(T_world_cam.shape)}"
        )
    N = T_world_cam.shape[0]
    M = inv_depth.shape[0] if inv_depth.ndim == 1 else -1
    if inv_depth.ndim != 1:
        raise ValueError(f"inv_depth must have shape (M,), got {tuple(inv_depth.shape)}")
    M = inv_depth.shape[0]
    if centres.shape != (M, 2):
        raise ValueError(
            f"centres must have shape ({M}, 2) to match inv_depth, got {tuple(centres.shape)}"
        )
    E = len(edges)
    for name, value in (("targets", targets), ("weights", weights)):
        if value.shape != (E, 2):
            raise ValueError(
                f"{name} must have shape ({E}, 2), one row per edge, got {tuple(value.shape)}"
            )
    if free_poses.shape != (N,) or free_poses.dtype != torch.bool:
        raise ValueError(f"free_poses must be a bool tensor of shape ({N},)")
    floats = [T_world_cam.data, inv_depth, centres, targets, weights]
    if axes is not None:
        _check_axes(axes, E)
        floats.append(axes)
    dtypes = {t.dtype for t in floats}
    if len(dtypes) != 1:
        raise TypeError(
            "poses, inv_depth, centres, targets, weights and axes must share one dtype, "
            f"got {dtypes}"
        )
    edges.check_bounds(N, M)
    if not bool(torch.isfinite(T_world_cam.data).all()):
        raise ValueError("T_world_cam contains non-finite values")
    if not bool(torch.isfinite(inv_depth).all()) or not bool(torch.isfinite(centres).all()):
        raise ValueError("inv_depth or centres contain non-finite values")


def _check_axes(axes: torch.Tensor, E: int) -> None:
    """``axes`` must be (E, 2, 2) with orthonormal rows where finite (an edge with a
    non-finite axis is bad input: it gets zero weight)."""
    if axes.shape != (E, 2, 2):
        raise ValueError(
            f"axes must have shape ({E}, 2, 2), two unit rows per edge, got {tuple(axes.shape)}"
        )
    axes = axes.detach()
    finite = torch.isfinite(axes).flatten(1).all(1)
    eye = torch.eye(2, dtype=axes.dtype, device=axes.device)
    gram = axes[finite] @ axes[finite].transpose(1, 2)
    if gram.numel() and float((gram - eye).abs().max()) > AXES_TOLERANCE:
        raise ValueError("axes must hold two orthonormal rows per edge (a rotation or reflection)")


def _weighted_cost(residuals: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """½ Σ w r², the objective the solver minimises."""
    return 0.5 * (weights * residuals * residuals).sum()


def bundle_adjust(
    T_world_cam: SE3,
    inv_depth: torch.Tensor,
    centres: torch.Tensor,
    intrinsics: torch.Tensor,
    edges: Edges,
    targets: torch.Tensor,
    weights: torch.Tensor,
    free_poses: torch.Tensor | None = None,
    image_size: tuple[int, int] | None = None,
    config: BAConfig | None = None,
    axes: torch.Tensor | None = None,
) -> BAResult:
    """Run ``config.iterations`` damped Gauss-Newton steps of the weighted BA.

    Args:
        T_world_cam: (N,) camera-to-world poses, the initial estimate.
        inv_depth: (M,) inverse depth of each patch, the initial estimate.
        centres: (M, 2) pixel of each patch centre in its own frame.
        intrinsics: (4,) or (N, 4) ``[fx, fy, cx, cy]``.
        edges: E edges ``(source, target, patch)``; ``source`` must be the patch's frame.
        targets: (E, 2) target pixels P̂ in the target frames.
        weights: (E, 2) confidence weights Σ ≥ 0 per edge and axis.
        free_poses: (N,) bool, the poses to optimise; default all but the first.
        image_size: ``(height, width)`` for the out-of-image gate; default ``2·(cy, cx)``.
        config: solver settings.
        axes: (E, 2, 2) optional: the axes ``weights`` apply on, two orthonormal rows per
            edge (image directions); default the image's x and y.

    Bad network output (NaN/inf or negative targets or weights, NaN/inf axes) does not
    crash the solver:
    those edges get zero weight and ``status.edges_bad_input`` counts them. A system that
    cannot be factorised gets more damping, then the step is skipped (``status``).
    """
    config = config or BAConfig()
    if len(T_world_cam.shape) != 1:
        raise ValueError(
            f"T_world_cam must hold a 1-D batch of N poses, got {tuple(T_world_cam.shape)}"
        )
    N = T_world_cam.shape[0]
    if free_poses is None:
        free_poses = torch.arange(N, device=inv_depth.device) > 0
    _check_inputs(
        T_world_cam, inv_depth, centres, intrinsics, edges, targets, weights, free_poses, axes
    )
    M = inv_depth.shape[0]
    intrinsics = intrinsics.to(T_world_cam.dtype)

    good = (
        torch.isfinite(targets).all(-1) & torch.isfinite(weights).all(-1) & (weights >= 0).all(-1)
    )
    if axes is not None:
        good &= torch.isfinite(axes).flatten(1).all(1)
        axes = torch.where(
            good[:, None, None], axes, torch.eye(2, dtype=axes.dtype, device=axes.device)
        )
    targets = torch.where(good[:, None], targets, torch.zeros_like(targets))
    weights = torch.where(good[:, None], weights, torch.zeros_like(weights))

    free_ids = torch.nonzero(free_poses).flatten()
    n = int(free_ids.numel())
    free_index = torch.full((N,), -1, dtype=torch.long, device=free_poses.device)
    free_index[free_ids] = torch.arange(n, device=free_poses.device)

    taken = skipped = retries = 0
    costs: list[torch.Tensor] = []
    messages: list[str] = []
    lin = None
    for _ in range(config.iterations):
        lin = _linearize(
            T_world_cam,
            inv_depth,
            centres,
            intrinsics,
            edges,
            targets,
            weights,
            axes,
            image_size,
            config,
        )
        costs.append(_weighted_cost(lin.residuals, lin.weights).detach())
        eqs = _accumulate(lin, edges, free_index, n, M)
        step = _solve(eqs, n, config)
        retries += step.damping_increases
        if step.message:
            messages.append(step.message)
        if step.dz is None:
            skipped += 1
            continue
        taken += 1
        if step.dx is not None:
            updated = T_world_cam[free_ids].retract(step.dx.to(T_world_cam.dtype))
            T_world_cam = SE3(T_world_cam.data.index_put((free_ids,), updated.data))
        inv_depth = (inv_depth + step.dz).clamp(config.inv_depth_min, config.inv_depth_max)

    counts = [int((~good).sum())]
    if lin is not None:
        counts += [int(lin.behind.sum()), int(lin.outlier.sum())]
    else:
        counts += [0, 0]
    status = BAStatus(
        iterations=config.iterations,
        steps_taken=taken,
        steps_skipped=skipped,
        damping_increases=retries,
        num_edges=len(edges),
        edges_bad_input=counts[0],
        edges_behind_camera=counts[1],
        edges_outliers=counts[2],
        costs=tuple(float(c) for c in costs),
        messages=tuple(messages),
    )
    return BAResult(T_world_cam=T_world_cam, inv_depth=inv_depth, status=status)
