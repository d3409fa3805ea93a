"""Lie groups SO(3), SE(3) and Sim(3) on PyTorch tensors.

Storage (last dimension of ``data``), the same order as TUM trajectory files:

* ``SE3``: ``[tx, ty, tz, qx, qy, qz, qw]`` (7 values), a unit quaternion ``q``.
* ``Sim3``: ``[tx, ty, tz, qx, qy, qz, qw, s]`` (8 values), scale ``s > 0``.

Tangent vectors (Lie algebra coordinates):

* se(3): ``xi = [rho (3), phi (3)]``, translation part first; ``Exp(xi)`` is the 4×4 matrix
  exponential of ``hat(xi) = [[phi^, rho], [0, 0]]``.
* sim(3): ``[rho (3), phi (3), sigma (1)]`` with ``hat = [[phi^ + sigma I, rho], [0, 0]]``,
  so ``s = exp(sigma)``.

Every operation is batched over leading dimensions, works in float32 and float64 on any
device (dtype and device come from the inputs) and is differentiable, including at the
identity (small-angle branches use Taylor series, never a division by a vanishing angle).
The adjoint satisfies ``T · Exp(xi) · T⁻¹ = Exp(Ad(T) xi)``.

One module for the three groups (over the 450 lines the project aims at): SE(3) and Sim(3)
are built on the same SO(3) series and Jacobian coefficients, which stay beside them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

# Below this squared angle (rad²) the closed forms are replaced by Taylor series. The
# series are kept to enough terms that their truncation error at the switch point is
# below float64 round-off (next term ~θ^10 / 10! at θ = 0.1).
SMALL_ANGLE_SQ = 1e-2


def _check_last_dim(x: torch.Tensor, size: int, name: str) -> None:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.ndim == 0 or x.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {tuple(x.shape)}")
    if not x.dtype.is_floating_point:
        raise TypeError(f"{name} must be a floating-point tensor, got {x.dtype}")


def hat(v: torch.Tensor) -> torch.Tensor:
    """Skew-symmetric matrix ``v^`` (..., 3, 3) with ``v^ w = v × w``."""
    _check_last_dim(v, 3, "v")
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape[:-1], 3, 3)


# --------------------------------------------------------------------------- quaternions


def quat_multiply(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Hamilton product of quaternions stored as ``[x, y, z, w]``."""
    x1, y1, z1, w1 = q1.unbind(-1)
    x2, y2, z2, w2 = q2.unbind(-1)
    return torch.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        dim=-1,
    )


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([-q[..., :3], q[..., 3:]], dim=-1)


def quat_rotate(q: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Rotate points ``p`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    if q.shape[:-1] != p.shape[:-1]:
        batch = torch.broadcast_shapes(q.shape[:-1], p.shape[:-1])
        q, p = q.expand(*batch, 4), p.expand(*batch, 3)
    qv = q[..., :3]
    w = q[..., 3:]
    uv = 2.0 * torch.linalg.cross(qv, p, dim=-1)
    return p + w * uv + torch.linalg.cross(qv, uv, dim=-1)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    x, y, z, w = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternions ``[x, y, z, w]`` (w ≥ 0) of rotation matrices (..., 3, 3).

    Shepperd's method: of the four algebraically equivalent formulas, each element uses the
    one with the largest (best conditioned) square root.
    """
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {tuple(R.shape)}")
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # Candidate k has its k-th component computed from a square root (x, y, z, w order).
    diag = torch.stack([m00 - m11 - m22, m11 - m00 - m22, m22 - m00 - m11, trace], dim=-1)
    root = torch.sqrt((1.0 + diag).clamp(min=1e-12))  # = 2 |q_k| for the chosen k
    half_inv = 0.5 / root
    cand = torch.stack(
        [
            torch.stack([0.5 * root[..., 0], (m01 + m10) * half_inv[..., 0],
                         (m02 + m20) * half_inv[..., 0], (m21 - m12) * half_inv[..., 0]], -1),
            torch.stack([(m01 + m10) * half_inv[..., 1], 0.5 * root[..., 1],
                         (m12 + m21) * half_inv[..., 1], (m02 - m20) * half_inv[..., 1]], -1),
            torch.stack([(m02 + m20) * half_inv[..., 2], (m12 + m21) * half_inv[..., 2],
                         0.5 * root[..., 2], (m10 - m01) * half_inv[..., 2]], -1),
            torch.stack([(m21 - m12) * half_inv[..., 3], (m02 - m20) * half_inv[..., 3],
                         (m10 - m01) * half_inv[..., 3], 0.5 * root[..., 3]], -1),
        ],
        dim=-2,
    )  # fmt: skip
    best = diag.argmax(dim=-1)
    q = torch.gather(cand, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = torch.where(q[..., 3:] < 0, -q, q)
    return q / q.norm(dim=-1, keepdim=True)


# ------------------------------------------------------------------------------- SO(3)


def _small(theta_sq: torch.Tensor) -> torch.Tensor:
    return theta_sq < SMALL_ANGLE_SQ


def _safe(theta_sq: torch.Tensor) -> torch.Tensor:
    """θ² with the small-angle entries replaced by 1, so closed forms never divide by 0."""
    return torch.where(_small(theta_sq), torch.ones_like(theta_sq), theta_sq)


def so3_exp_quat(phi: torch.Tensor) -> torch.Tensor:
    """Unit quaternion of ``Exp(phi)`` for rotation vectors (..., 3)."""
    theta_sq = (phi * phi).sum(-1, keepdim=True)
    t2 = theta_sq
    theta = torch.sqrt(_safe(theta_sq))
    # sin(θ/2)/θ and cos(θ/2), Taylor in θ² near 0.
    imag_series = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0 - t2**3 / 645120.0 + t2**4 / 185794560.0
    real_series = 1.0 - t2 / 8.0 + t2 * t2 / 384.0 - t2**3 / 46080.0 + t2**4 / 10321920.0
    imag = torch.where(_small(theta_sq), imag_series, torch.sin(0.5 * theta) / theta)
    real = torch.where(_small(theta_sq), real_series, torch.cos(0.5 * theta))
    return torch.cat([imag * phi, real], dim=-1)


def so3_log_quat(q: torch.Tensor) -> torch.Tensor:
    """Rotation vector (..., 3) of unit quaternions (..., 4); the angle is in [0, π]."""
    q = torch.where(q[..., 3:] < 0, -q, q)
    qv, w = q[..., :3], q[..., 3:]
    n_sq = (qv * qv).sum(-1, keepdim=True)
    # θ/n = 2 atan(n/w)/n. Near θ = 0 use the series of atan(x)/x in x² = n²/w².
    # Both branches are evaluated; each gets safe inputs so neither yields inf/NaN gradients.
    small = n_sq < SMALL_ANGLE_SQ * (w * w)
    w_s = torch.where(small, w, torch.ones_like(w))
    x_sq = torch.where(small, n_sq / (w_s * w_s), torch.zeros_like(n_sq))
    series = (2.0 / w_s) * (
        1.0 - x_sq / 3.0 + x_sq * x_sq / 5.0 - x_sq**3 / 7.0 + x_sq**4 / 9.0 - x_sq**5 / 11.0
    )
    n = torch.sqrt(torch.where(small, torch.ones_like(n_sq), n_sq))
    closed = 2.0 * torch.atan2(n, w) / n
    return torch.where(small, series, closed) * qv


def _so3_left_jacobian_coeffs(theta_sq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Coefficients of ``V = I + a phi^ + b phi^²`` (the SO(3) left Jacobian)."""
    t2 = theta_sq
    theta = torch.sqrt(_safe(theta_sq))
    a_series = 0.5 - t2 / 24.0 + t2 * t2 / 720.0 - t2**3 / 40320.0 + t2**4 / 3628800.0
    b_series = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2**3 / 362880.0 + t2**4 / 39916800.0
    half_sin = torch.sin(0.5 * theta)
    a_closed = 2.0 * half_sin * half_sin / (theta * theta)  # (1 - cos θ)/θ², no cancellation
    b_closed = (theta - torch.sin(theta)) / (theta * theta * theta)
    small = _small(theta_sq)
    return torch.where(small, a_series, a_closed), torch.where(small, b_series, b_closed)


def _so3_left_jacobian_inv_coeff(theta_sq: torch.Tensor) -> torch.Tensor:
    """Coefficient ``c`` of ``V⁻¹ = I - ½ phi^ + c phi^²``; stable up to θ = π."""
    t2 = theta_sq
    theta = torch.sqrt(_safe(theta_sq))
    series = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2**3 / 1209600.0
    closed = 1.0 / (theta * theta) - 1.0 / (2.0 * theta * torch.tan(0.5 * theta))
    return torch.where(_small(theta_sq), series, closed)


# ------------------------------------------------------------------------------- SE(3)


@dataclass(frozen=True)
class SE3:
    """Batched rigid transforms; ``data`` is (..., 7) ``[t, q_xyzw]``."""

    data: torch.Tensor

    def __post_init__(self) -> None:
        _check_last_dim(self.data, 7, "SE3 data")

    # -- construction
    @staticmethod
    def identity(
        *shape: int, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None
    ) -> SE3:
        data = torch.zeros(*shape, 7, dtype=dtype, device=device)
        data[..., 6] = 1.0
        return SE3(data)

    @staticmethod
    def from_translation_quaternion(t: torch.Tensor, q: torch.Tensor) -> SE3:
        _check_last_dim(t, 3, "t")
        _check_last_dim(q, 4, "q")
        return SE3(torch.cat([t, q / q.norm(dim=-1, keepdim=True)], dim=-1))

    @staticmethod
    def from_matrix(M: torch.Tensor) -> SE3:
        if M.ndim < 2 or M.shape[-2:] not in ((4, 4), (3, 4)):
            raise ValueError(f"M must have shape (..., 4, 4) or (..., 3, 4), got {tuple(M.shape)}")
        return SE3(torch.cat([M[..., :3, 3], matrix_to_quat(M[..., :3, :3])], dim=-1))

    @staticmethod
    def exp(xi: torch.Tensor) -> SE3:
        """``Exp`` of tangent vectors ``[rho, phi]`` (..., 6)."""
        _check_last_dim(xi, 6, "xi")
        rho, phi = xi[..., :3], xi[..., 3:]
        q = so3_exp_quat(phi)
        a, b = _so3_left_jacobian_coeffs((phi * phi).sum(-1, keepdim=True))
        phi_x_rho = torch.linalg.cross(phi, rho, dim=-1)
        t = rho + a * phi_x_rho + b * torch.linalg.cross(phi, phi_x_rho, dim=-1)
        return SE3(torch.cat([t, q], dim=-1))

    # -- accessors
    @property
    def translation(self) -> torch.Tensor:
        return self.data[..., :3]

    @property
    def quaternion(self) -> torch.Tensor:
        return self.data[..., 3:]

    @property
    def shape(self) -> torch.Size:
        return self.data.shape[:-1]

    @property
    def dtype(self) -> torch.dtype:
        return self.data.dtype

    @property
    def device(self) -> torch.device:
        return self.data.device

    def __len__(self) -> int:
        return self.data.shape[0]

    def __getitem__(self, index: object) -> SE3:
        if isinstance(index, tuple):
            return SE3(self.data[(*index, slice(None))])
        return SE3(self.data[index])

    def to(self, *args: object, **kwargs: object) -> SE3:
        return SE3(self.data.to(*args, **kwargs))

    def detach(self) -> SE3:
        return SE3(self.data.detach())

    def rotation_matrix(self) -> torch.Tensor:
        return quat_to_matrix(self.quaternion)

    def matrix(self) -> torch.Tensor:
        """Homogeneous 4×4 matrices (..., 4, 4)."""
        top = torch.cat([self.rotation_matrix(), self.translation[..., None]], dim=-1)
        bottom = torch.zeros_like(top[..., :1, :])
        bottom[..., 0, 3] = 1.0
        return torch.cat([top, bottom], dim=-2)

    # -- group operations
    def compose(self, other: SE3) -> SE3:
        q1 = self.quaternion
        t = self.translation + quat_rotate(q1, other.translation)
        return SE3(torch.cat([t, quat_multiply(q1, other.quaternion)], dim=-1))

    def __mul__(self, other: SE3) -> SE3:
        return self.compose(other)

    def inv(self) -> SE3:
        q_inv = quat_conjugate(self.quaternion)
        t_inv = -quat_rotate(q_inv, self.translation)
        return SE3(torch.cat([t_inv, q_inv], dim=-1))

    def act(self, points: torch.Tensor) -> torch.Tensor:
        """Transform points (..., 3), or homogeneous (..., 4) ``[X, W]`` → ``[RX + tW, W]``."""
        if points.shape[-1] == 4:
            xyz = quat_rotate(self.quaternion, points[..., :3])
            xyz = xyz + self.translation * points[..., 3:]
            return torch.cat([xyz, points[..., 3:]], dim=-1)
        _check_last_dim(points, 3, "points")
        return quat_rotate(self.quaternion, points) + self.translation

    def log(self) -> torch.Tensor:
        """Tangent vectors ``[rho, phi]`` (..., 6) with ``Exp(log(T)) = T``."""
        phi = so3_log_quat(self.quaternion)
        c = _so3_left_jacobian_inv_coeff((phi * phi).sum(-1, keepdim=True))
        t = self.translation
        phi_x_t = torch.linalg.cross(phi, t, dim=-1)
        rho = t - 0.5 * phi_x_t + c * torch.linalg.cross(phi, phi_x_t, dim=-1)
        return torch.cat([rho, phi], dim=-1)

    def adjoint(self) -> torch.Tensor:
        """Adjoint matrices (..., 6, 6): ``[[R, t^ R], [0, R]]`` for ``[rho, phi]`` ordering."""
        R = self.rotation_matrix()
        tR = hat(self.translation) @ R
        zeros = torch.zeros_like(R)
        top = torch.cat([R, tR], dim=-1)
        bottom = torch.cat([zeros, R], dim=-1)
        return torch.cat([top, bottom], dim=-2)

    def retract(self, xi: torch.Tensor) -> SE3:
        """Right (body-frame) update ``T · Exp(xi)``, the update rule of the bundle adjustment."""
        return self.compose(SE3.exp(xi))


# ------------------------------------------------------------------------------- Sim(3)


def _sim3_hat_linear(phi: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """The 3×3 linear part ``phi^ + sigma I`` of a sim(3) element."""
    eye = torch.eye(3, dtype=phi.dtype, device=phi.device)
    return hat(phi) + sigma[..., None, None] * eye


def _sim3_w_matrix(phi: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """``W = ∫_0^1 exp(s A) ds`` with ``A = phi^ + sigma I``, the map ``rho ↦ t`` of Exp.

    Computed as the top-right block of ``exp([[A, I], [0, 0]])``: exact for any angle and
    scale (no special cases for small θ or σ) and differentiable through ``matrix_exp``.
    """
    A = _sim3_hat_linear(phi, sigma)
    eye = torch.eye(3, dtype=phi.dtype, device=phi.device).expand_as(A)
    zeros = torch.zeros_like(A)
    block = torch.cat([torch.cat([A, eye], -1), torch.cat([zeros, zeros], -1)], -2)
    return torch.linalg.matrix_exp(block)[..., :3, 3:]


@dataclass(frozen=True)
class Sim3:
    """Batched similarity transforms ``p ↦ s R p + t``; ``data`` is (..., 8) ``[t, q, s]``."""

    data: torch.Tensor

    def __post_init__(self) -> None:
        _check_last_dim(self.data, 8, "Sim3 data")

    @staticmethod
    def identity(
        *shape: int, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None
    ) -> Sim3:
        data = torch.zeros(*shape, 8, dtype=dtype, device=device)
        data[..., 6] = 1.0
        data[..., 7] = 1.0
        return Sim3(data)

    @staticmethod
    def from_parts(t: torch.Tensor, q: torch.Tensor, s: torch.Tensor) -> Sim3:
        _check_last_dim(t, 3, "t")
        _check_last_dim(q, 4, "q")
        s = torch.as_tensor(s, dtype=t.dtype, device=t.device).expand(t.shape[:-1])
        return Sim3(torch.cat([t, q / q.norm(dim=-1, keepdim=True), s[..., None]], dim=-1))

    @staticmethod
    def from_matrix(M: torch.Tensor) -> Sim3:
        """From 4×4 matrices ``[[s R, t], [0, 1]]``."""
        if M.ndim < 2 or M.shape[-2:] not in ((4, 4), (3, 4)):
            raise ValueError(f"M must have shape (..., 4, 4) or (..., 3, 4), got {tuple(M.shape)}")
        sR = M[..., :3, :3]
        s = torch.linalg.det(sR).abs() ** (1.0 / 3.0)
        q = matrix_to_quat(sR / s[..., None, None])
        return Sim3(torch.cat([M[..., :3, 3], q, s[..., None]], dim=-1))

    @staticmethod
    def exp(xi: torch.Tensor) -> Sim3:
        """``Exp`` of tangent vectors ``[rho, phi, sigma]`` (..., 7)."""
        _check_last_dim(xi, 7, "xi")
        rho, phi, sigma = xi[..., :3], xi[..., 3:6], xi[..., 6]
        t = (_sim3_w_matrix(phi, sigma) @ rho[..., None])[..., 0]
        return Sim3(torch.cat([t, so3_exp_quat(phi), torch.exp(sigma)[..., None]], dim=-1))

    @staticmethod
    def from_se3(T: SE3, scale: torch.Tensor | float = 1.0) -> Sim3:
        return Sim3.from_parts(T.translation, T.quaternion, torch.as_tensor(scale))

    @property
    def translation(self) -> torch.Tensor:
        return self.data[..., :3]

    @property
    def quaternion(self) -> torch.Tensor:
        return self.data[..., 3:7]

    @property
    def scale(self) -> torch.Tensor:
        return self.data[..., 7]

    @property
    def shape(self) -> torch.Size:
        return self.data.shape[:-1]

    def __len__(self) -> int:
        return self.data.shape[0]

    def __getitem__(self, index: object) -> Sim3:
        if isinstance(index, tuple):
            return Sim3(self.data[(*index, slice(None))])
        return Sim3(self.data[index])

    def rotation_matrix(self) -> torch.Tensor:
        return quat_to_matrix(self.quaternion)

    def matrix(self) -> torch.Tensor:
        sR = self.scale[..., None, None] * self.rotation_matrix()
        top = torch.cat([sR, self.translation[..., None]], dim=-1)
        bottom = torch.zeros_like(top[..., :1, :])
        bottom[..., 0, 3] = 1.0
        return torch.cat([top, bottom], dim=-2)

    def compose(self, other: Sim3) -> Sim3:
        q1, s1 = self.quaternion, self.scale[..., None]
        t = self.translation + s1 * quat_rotate(q1, other.translation)
        q = quat_multiply(q1, other.quaternion)
        return Sim3(torch.cat([t, q, s1 * other.scale[..., None]], dim=-1))

    def __mul__(self, other: Sim3) -> Sim3:
        return self.compose(other)

    def inv(self) -> Sim3:
        q_inv = quat_conjugate(self.quaternion)
        s_inv = 1.0 / self.scale[..., None]
        t_inv = -s_inv * quat_rotate(q_inv, self.translation)
        return Sim3(torch.cat([t_inv, q_inv, s_inv], dim=-1))

    def act(self, points: torch.Tensor) -> torch.Tensor:
        _check_last_dim(points, 3, "points")
        return self.scale[..., None] * quat_rotate(self.quaternion, points) + self.translation

    def log(self) -> torch.Tensor:
        phi = so3_log_quat(self.quaternion)
        sigma = torch.log(self.scale)
        W = _sim3_w_matrix(phi, sigma)
        rho = torch.linalg.solve(W, self.translation[..., None])[..., 0]
        return torch.cat([rho, phi, sigma[..., None]], dim=-1)

    def adjoint(self) -> torch.Tensor:
        """Adjoint (..., 7, 7): ``[[s R, t^ R, -t], [0, R, 0], [0, 0, 1]]``."""
        R = self.rotation_matrix()
        t = self.translation
        s = self.scale[..., None, None]
        z33 = torch.zeros_like(R)
        z31 = torch.zeros_like(t[..., None])
        one = torch.ones_like(t[..., :1, None])
        rows = [
            torch.cat([s * R, hat(t) @ R, -t[..., None]], dim=-1),
            torch.cat([z33, R, z31], dim=-1),
            torch.cat([z31.transpose(-1, -2), z31.transpose(-1, -2), one], dim=-1),
        ]
        return torch.cat(rows, dim=-2)

    def transform_se3(self, T: SE3) -> SE3:
        """Apply the similarity to camera poses: ``R' = R_S R``, ``t' = s R_S t + t_S``."""
        q = quat_multiply(self.quaternion.expand_as(T.quaternion), T.quaternion)
        return SE3(torch.cat([self.act(T.translation), q], dim=-1))
