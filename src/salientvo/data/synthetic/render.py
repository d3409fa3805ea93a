"""A CPU rasteriser for scenes of textured planar quads, with exact depth.

Each quad is drawn by inverse mapping over the pixels of its projected bounding box: for a
plane, the inverse depth and the two plane coordinates of the ray through a pixel are
ratios of affine functions of the pixel, so each costs a few array operations. Textures
are sampled bilinearly (``cv2.remap``, tiled) from the mip level that matches each
pixel's footprint, the colour image is supersampled and area-averaged (antialiasing),
and a z-buffer resolves visibility.

Depth is rendered separately at the pixel centres of the output resolution, so
``depth[v, u]`` is the exact z (metres along the optical axis) of the surface seen through
pixel (u, v). The camera convention is the project's: x right, y down, z forward;
``T_world_cam`` maps camera to world.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from salientvo.data.synthetic.scene import Quad, Scene

#: geometry closer to the camera than this is clipped (metres)
NEAR_M = 0.05
#: the texture footprint (for the mip level) is evaluated on a grid of this stride (pixels)
FOOTPRINT_STRIDE = 4
#: cv2.remap stores coordinates in 16-bit integers; larger ones are folded first
REMAP_COORD_LIMIT = 30000.0


@dataclass(frozen=True)
class PinholeCamera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError("focal lengths must be positive")

    def scaled(self, factor: int) -> PinholeCamera:
        """The camera of an image ``factor`` times larger (pixel centres at integers)."""
        return PinholeCamera(
            self.width * factor,
            self.height * factor,
            self.fx * factor,
            self.fy * factor,
            (self.cx + 0.5) * factor - 0.5,
            (self.cy + 0.5) * factor - 0.5,
        )

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        return (self.fx, self.fy, self.cx, self.cy)


@dataclass(frozen=True)
class RenderConfig:
    #: colour samples per pixel along each axis (area-averaged)
    supersample: int = 2


@dataclass(frozen=True)
class RenderedView:
    image: np.ndarray  # (H, W, 3) float32 in [0, 1]
    depth: np.ndarray  # (H, W) float32 metres


@dataclass(frozen=True)
class _QuadInCamera:
    origin: np.ndarray
    normal: np.ndarray
    offset: float  # normal · origin (camera frame)
    dual_u: np.ndarray  # s = (X - origin) · dual_u
    dual_v: np.ndarray
    corners: np.ndarray  # (4, 3)


def _quads_in_camera(scene: Scene, R: np.ndarray, t: np.ndarray) -> list[tuple[int, _QuadInCamera]]:
    """All quads in the camera frame (vectorised), without those entirely behind the near
    plane or entirely outside one side of a 90° view cone (exactness is left to the
    per-pixel tests; this only skips quads that cannot be visible)."""
    arrays = scene.quad_arrays
    o = arrays.origins @ R.T + t
    u = arrays.edges_u @ R.T
    v = arrays.edges_v @ R.T
    n = arrays.normals @ R.T
    corners = np.stack([o, o + u, o + u + v, o + v], axis=1)  # (Q, 4, 3)
    x, y, z = corners[..., 0], corners[..., 1], corners[..., 2]
    outside = (x > z).all(1) | (-x > z).all(1) | (y > z).all(1) | (-y > z).all(1)
    visible = (z >= NEAR_M).any(1) & ~outside
    du = np.cross(v, n)
    du /= np.einsum("qi,qi->q", u, du)[:, None]
    dv = np.cross(n, u)
    dv /= np.einsum("qi,qi->q", v, dv)[:, None]
    offset = np.einsum("qi,qi->q", n, o)
    return [
        (int(k), _QuadInCamera(o[k], n[k], float(offset[k]), du[k], dv[k], corners[k]))
        for k in np.flatnonzero(visible)
    ]


def _clip_near(polygon: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon (K, 3) against z >= near."""
    out = []
    k = len(polygon)
    for i in range(k):
        a, b = polygon[i], polygon[(i + 1) % k]
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            w = (near - a[2]) / (b[2] - a[2])
            out.append(a + w * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _bbox(q: _QuadInCamera, cam: PinholeCamera) -> tuple[int, int, int, int] | None:
    poly = _clip_near(q.corners, NEAR_M)
    if len(poly) < 3:
        return None
    u = cam.fx * poly[:, 0] / poly[:, 2] + cam.cx
    v = cam.fy * poly[:, 1] / poly[:, 2] + cam.cy
    x0 = max(int(np.floor(u.min())), 0)
    x1 = min(int(np.ceil(u.max())) + 1, cam.width)
    y0 = max(int(np.floor(v.min())), 0)
    y1 = min(int(np.ceil(v.max())) + 1, cam.height)
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, x1, y0, y1


@dataclass(frozen=True)
class _Coverage:
    inv_z: np.ndarray  # (h, w)
    s: np.ndarray
    t: np.ndarray
    inside: np.ndarray  # bool


def _coverage(
    q: _QuadInCamera, cam: PinholeCamera, box: tuple[int, int, int, int]
) -> _Coverage | None:
    """Inverse depth and plane coordinates of the rays through the pixels of ``box``."""
    if abs(q.offset) < 1e-9:
        return None  # the plane contains the camera centre: seen edge-on
    x0, x1, y0, y1 = box
    # Ray through pixel (u, v): r = ((u - cx)/fx, (v - cy)/fy, 1); every quantity below is
    # an affine function of (u, v): f = a·xr + b·yr + c with xr, yr the ray's x and y.
    xr = ((np.arange(x0, x1, dtype=np.float32) - cam.cx) / cam.fx)[None, :]
    yr = ((np.arange(y0, y1, dtype=np.float32) - cam.cy) / cam.fy)[:, None]

    def affine(vec: np.ndarray, scale: float = 1.0) -> np.ndarray:
        a, b, c = (np.float32(x * scale) for x in vec)
        return a * xr + (b * yr + c)

    inv_z = affine(q.normal, 1.0 / q.offset)  # n·(z r) = offset  =>  1/z = n·r / offset
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(1.0) / inv_z
        s = affine(q.dual_u) * z - np.float32(q.origin @ q.dual_u)
        t = affine(q.dual_v) * z - np.float32(q.origin @ q.dual_v)
    inside = (inv_z > 0) & (inv_z < 1.0 / NEAR_M) & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    return _Coverage(inv_z, s, t, inside)


def _step(a: np.ndarray, axis: int) -> np.ndarray:
    """|a[i+1] - a[i]| along an axis, the last entry repeated (0 for a single entry)."""
    if a.shape[axis] < 2:
        return np.zeros_like(a)
    d = np.abs(np.diff(a, axis=axis))
    last = d[:, -1:] if axis == 1 else d[-1:]
    return np.concatenate([d, last], axis=axis)


def _draw_quad(quad: Quad, scene: Scene, cov: _Coverage, mask: np.ndarray, out: np.ndarray) -> None:
    """Write the quad's shaded colour into ``out`` (h, w, 3) where ``mask``.

    Textures are sampled from the mip level matching each pixel's footprint (texels per
    pixel); each level is processed over the bounding window of the pixels that use it.
    """
    shade = np.float32(quad.shade)
    if quad.flat_colour is not None:
        np.copyto(out, np.asarray(quad.flat_colour, np.float32) * shade, where=mask[..., None])
        return
    tex = scene.textures.textures[quad.texture]
    len_u = np.float32(np.linalg.norm(quad.edge_u) * quad.texels_per_metre)
    len_v = np.float32(np.linalg.norm(quad.edge_v) * quad.texels_per_metre)
    # Texture coordinates in level-0 texels (the texture tiles the quad).
    tx = cov.s * len_u
    ty = cov.t * len_v
    # The footprint changes slowly: evaluate it every FOOTPRINT_STRIDE pixels.
    k = FOOTPRINT_STRIDE
    gx, gy = tx[::k, ::k], ty[::k, ::k]
    footprint = np.maximum(
        np.maximum(_step(gx, 1), _step(gy, 1)), np.maximum(_step(gx, 0), _step(gy, 0))
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        coarse = np.floor(np.log2(np.maximum(footprint / k, 1.0)))
    coarse = np.clip(np.nan_to_num(coarse, nan=0.0), 0, len(tex.levels) - 1).astype(np.int8)
    levels = np.repeat(np.repeat(coarse, k, axis=0), k, axis=1)[: tx.shape[0], : tx.shape[1]]
    for level in np.unique(levels[mask]):
        sel = mask & (levels == level)
        rows = np.flatnonzero(sel.any(axis=1))
        cols = np.flatnonzero(sel.any(axis=0))
        window = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        image = tex.levels[int(level)]
        scale = np.float32(0.5**level)
        mx = tx[window] * scale
        my = ty[window] * scale
        # remap wraps with BORDER_WRAP but holds coordinates in 16 bits: fold large ones.
        # Pixels of the window outside the quad may hold NaN (rays parallel to its plane);
        # they are never copied out.
        if max(float(np.nanmax(mx)), float(np.nanmax(my))) > REMAP_COORD_LIMIT:
            with np.errstate(invalid="ignore"):
                mx = np.mod(mx, np.float32(image.shape[1]))
                my = np.mod(my, np.float32(image.shape[0]))
        sampled = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        sampled *= shade
        np.copyto(out[window], sampled, where=sel[window][..., None])


def _camera_from_world(T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R_wc, t_wc = T_world_cam[:3, :3], T_world_cam[:3, 3]
    return R_wc.T, -R_wc.T @ t_wc


def _covered_quads(
    scene: Scene, camera: PinholeCamera, T_world_cam: np.ndarray
) -> Iterator[tuple[int, tuple[int, int, int, int], _Coverage]]:
    """Each potentially visible quad with its pixel box and the coverage of that box."""
    R, t = _camera_from_world(T_world_cam)
    for index, q in _quads_in_camera(scene, R, t):
        box = _bbox(q, camera)
        cov = _coverage(q, camera, box) if box else None
        if cov is not None:
            yield index, box, cov


def render_depth(scene: Scene, camera: PinholeCamera, T_world_cam: np.ndarray) -> np.ndarray:
    """Exact z-depth (H, W) float32 at the pixel centres; +inf where nothing is seen."""
    zbuf = np.zeros((camera.height, camera.width), np.float32)  # inverse depth, 0 = far
    for _, (x0, x1, y0, y1), cov in _covered_quads(scene, camera, T_world_cam):
        view = zbuf[y0:y1, x0:x1]
        np.copyto(view, cov.inv_z, where=cov.inside & (cov.inv_z > view))
    with np.errstate(divide="ignore"):
        return (1.0 / zbuf).astype(np.float32)


def render_colour(scene: Scene, camera: PinholeCamera, T_world_cam: np.ndarray,
                  config: RenderConfig | None = None) -> np.ndarray:  # fmt: skip
    """Antialiased colour image (H, W, 3) float32 in [0, 1]."""
    config = config or RenderConfig()
    ss = camera.scaled(config.supersample)
    colour = np.zeros((ss.height, ss.width, 3), np.float32)
    zbuf = np.zeros((ss.height, ss.width), np.float32)
    for index, (x0, x1, y0, y1), cov in _covered_quads(scene, ss, T_world_cam):
        zview = zbuf[y0:y1, x0:x1]
        closer = cov.inside & (cov.inv_z > zview)
        if not closer.any():
            continue
        np.copyto(zview, cov.inv_z, where=closer)
        _draw_quad(scene.quads[index], scene, cov, closer, colour[y0:y1, x0:x1])
    if config.supersample == 1:
        return colour
    return cv2.resize(colour, (camera.width, camera.height), interpolation=cv2.INTER_AREA)


def render(scene: Scene, camera: PinholeCamera, T_world_cam: np.ndarray,
           config: RenderConfig | None = None) -> RenderedView:  # fmt: skip
    return RenderedView(
        image=render_colour(scene, camera, T_world_cam, config),
        depth=render_depth(scene, camera, T_world_cam),
    )
