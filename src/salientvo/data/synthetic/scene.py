"""Scenes made of textured planar quads, and the four scene families.

World frame: TartanAir's NED convention, x north, y east, z down; the ground is z = 0 and
heights are negative z. Every scene is closed (a sky box around open ones), so every pixel
sees geometry and has a finite depth.

A :class:`Quad` is the parallelogram ``origin + s·edge_u + t·edge_v``, s, t ∈ [0, 1], with
its texture tiled at ``texels_per_metre``. Obstacles (furniture, cars, buildings) are
axis-aligned boxes; the motion generators keep the camera out of them and inside the
scene's free space.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property

import numpy as np

from salientvo.data.synthetic.textures import TextureLibrary

#: the light direction (world, unit) for the per-face shading, and the ambient share
LIGHT_DIRECTION = np.array([0.3, 0.2, -0.93]) / np.linalg.norm([0.3, 0.2, -0.93])
AMBIENT = 0.55
#: distance of the sky box from the scene centre (metres)
SKY_DISTANCE_M = 150.0
#: outdoors the camera stays below these heights (metres)
STREET_CEILING_M = 4.0
OPEN_CEILING_M = 6.0


class SceneFamily(StrEnum):
    ROOM = "room"
    CORRIDOR = "corridor"
    STREET = "street"
    OPEN = "open"


@dataclass(frozen=True)
class Quad:
    origin: np.ndarray  # (3,)
    edge_u: np.ndarray  # (3,)
    edge_v: np.ndarray  # (3,)
    texture: int
    texels_per_metre: float
    #: brightness factor from the light (1 = fully lit)
    shade: float = 1.0
    #: a flat RGB colour instead of the texture (a textureless surface)
    flat_colour: tuple[float, float, float] | None = None

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.edge_u, self.edge_v)
        return n / np.linalg.norm(n)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle, ``lo`` < ``hi`` (world coordinates)."""

    lo: np.ndarray
    hi: np.ndarray

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Euclidean distance of points (..., 3) to the box (0 inside)."""
        d = np.maximum(np.maximum(self.lo - points, points - self.hi), 0.0)
        return np.linalg.norm(d, axis=-1)


@dataclass(frozen=True)
class QuadArrays:
    """The quads' geometry stacked into arrays (Q, 3), for vectorised transforms."""

    origins: np.ndarray
    edges_u: np.ndarray
    edges_v: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class Scene:
    family: SceneFamily
    quads: tuple[Quad, ...]
    obstacles: tuple[Box, ...]
    #: the camera stays inside this box; its faces count as surfaces for the clearance
    #: (a room's walls, floor and ceiling; the ground, the street's ends and a height cap)
    bounds_lo: np.ndarray
    bounds_hi: np.ndarray
    #: typical camera height above the ground (metres, positive)
    camera_height_m: float
    textures: TextureLibrary = field(repr=False)

    @cached_property
    def quad_arrays(self) -> QuadArrays:
        return QuadArrays(
            origins=np.stack([q.origin for q in self.quads]),
            edges_u=np.stack([q.edge_u for q in self.quads]),
            edges_v=np.stack([q.edge_v for q in self.quads]),
            normals=np.stack([q.normal for q in self.quads]),
        )

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance (...,) from points to the nearest obstacle or face of the bounds."""
        to_bounds = np.minimum(points - self.bounds_lo, self.bounds_hi - points).min(axis=-1)
        if not self.obstacles:
            return to_bounds
        to_boxes = np.min(np.stack([b.distance(points) for b in self.obstacles]), axis=0)
        return np.minimum(to_bounds, to_boxes)


def _shade(normal: np.ndarray) -> float:
    # Two-sided Lambert: the side facing the camera is lit the same either way.
    return float(AMBIENT + (1.0 - AMBIENT) * abs(normal @ LIGHT_DIRECTION))


def make_quad(origin, edge_u, edge_v, texture: int, texels_per_metre: float, flat=None) -> Quad:
    o, u, v = (np.asarray(x, dtype=np.float64) for x in (origin, edge_u, edge_v))
    n = np.cross(u, v)
    n = n / np.linalg.norm(n)
    return Quad(o, u, v, texture, texels_per_metre, _shade(n), flat)


def box_quads(lo, hi, texture: int, texels_per_metre: float, flat=None) -> list[Quad]:
    """The six faces of an axis-aligned box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    dx, dy, dz = hi - lo
    ex, ey, ez = np.array([dx, 0, 0]), np.array([0, dy, 0]), np.array([0, 0, dz])
    faces = [
        (lo, ey, ez), (lo + ex, ey, ez),  # x = lo, x = hi
        (lo, ex, ez), (lo + ey, ex, ez),  # y faces
        (lo, ex, ey), (lo + ez, ex, ey),  # z faces
    ]  # fmt: skip
    return [make_quad(o, u, v, texture, texels_per_metre, flat) for o, u, v in faces]


# ------------------------------------------------------------------------- families


@dataclass(frozen=True)
class SceneOptions:
    #: fraction of surfaces drawn in a flat colour (the "large textureless surfaces" effect)
    textureless_fraction: float = 0.0
    #: fraction of surfaces drawn with a procedural building finish (painted plaster,
    #: panels, floor tiles, ...: see ``textures``)
    finish_fraction: float = 0.0
    #: length of a street scene (metres); None draws one at random
    street_length_m: float | None = None


def _surface(rng: np.random.Generator, textures: TextureLibrary, options: SceneOptions):
    """A texture index and, for a textureless surface, its flat colour."""
    index = textures.pick(rng)
    # Drawn only when asked, so that scenes without finishes stay as they were.
    if options.finish_fraction > 0 and rng.random() < options.finish_fraction:
        return textures.pick_finish(rng), None
    if rng.random() < options.textureless_fraction:
        grey = float(rng.uniform(0.35, 0.85))
        tint = rng.uniform(-0.05, 0.05, 3)
        return index, tuple(float(np.clip(grey + t, 0, 1)) for t in tint)
    return index, None


def _density(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _interior(rng, textures, options, lo, hi, quads: list[Quad]) -> None:
    """Floor, ceiling and four walls of the box [lo, hi] (seen from inside)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    size = hi - lo
    ex, ey, ez = np.array([size[0], 0, 0]), np.array([0, size[1], 0]), np.array([0, 0, size[2]])
    for origin, u, v in ((lo, ex, ey), (lo + ez, ex, ey)):  # ceiling (z = lo), floor (z = hi)
        tex, flat = _surface(rng, textures, options)
        quads.append(make_quad(origin, u, v, tex, _density(rng, 60, 200), flat))
    for origin, u, v in ((lo, ey, ez), (lo + ex, ey, ez), (lo, ex, ez), (lo + ey, ex, ez)):
        tex, flat = _surface(rng, textures, options)
        quads.append(make_quad(origin, u, v, tex, _density(rng, 60, 200), flat))


def _furniture(
    rng, textures, options, lo, hi, count: int, quads, obstacles, keep_free_y=None
) -> None:
    """Boxes standing on the floor (z = hi[2]) inside [lo, hi] in x and y."""
    floor_z = hi[2]
    for _ in range(count):
        w, d = rng.uniform(0.4, 1.6, 2)
        h = rng.uniform(0.4, 2.0)
        x = rng.uniform(lo[0] + 0.2, hi[0] - 0.2 - w)
        y = rng.uniform(lo[1] + 0.2, hi[1] - 0.2 - d)
        if keep_free_y is not None and (y < keep_free_y[1] and y + d > keep_free_y[0]):
            continue  # leave the corridor's walkway free
        b_lo, b_hi = np.array([x, y, floor_z - h]), np.array([x + w, y + d, floor_z])
        tex, flat = _surface(rng, textures, options)
        quads.extend(box_quads(b_lo, b_hi, tex, _density(rng, 150, 400), flat))
        obstacles.append(Box(b_lo, b_hi))


def _sky_box(rng, textures, centre: np.ndarray, quads: list[Quad]) -> None:
    c = np.asarray(centre, float)
    r = SKY_DISTANCE_M
    lo = c - r
    lo[2] = -r
    hi = c + r
    hi[2] = 0.0
    tex = textures.sky
    size = hi - lo
    ex, ey, ez = np.array([size[0], 0, 0]), np.array([0, size[1], 0]), np.array([0, 0, size[2]])
    for origin, u, v in (
        (lo, ex, ey),
        (lo, ey, ez),
        (lo + ex, ey, ez),
        (lo, ex, ez),
        (lo + ey, ex, ez),
    ):
        quads.append(make_quad(origin, u, v, tex, 4.0))


def _ground(rng, textures, options, centre: np.ndarray, quads: list[Quad]) -> None:
    """The ground plane z = 0, as wide as the sky box."""
    r = SKY_DISTANCE_M
    tex, flat = _surface(rng, textures, options)
    origin = np.array([centre[0] - r, centre[1] - r, 0.0])
    quads.append(make_quad(origin, [2 * r, 0, 0], [0, 2 * r, 0], tex, _density(rng, 25, 60), flat))


def build_room(rng, textures, options) -> Scene:
    size = np.array([rng.uniform(5, 10), rng.uniform(5, 10), rng.uniform(2.6, 3.5)])
    lo, hi = np.array([0.0, 0.0, -size[2]]), np.array([size[0], size[1], 0.0])
    quads: list[Quad] = []
    obstacles: list[Box] = []
    _interior(rng, textures, options, lo, hi, quads)
    _furniture(rng, textures, options, lo, hi, int(rng.integers(4, 10)), quads, obstacles)
    return Scene(SceneFamily.ROOM, tuple(quads), tuple(obstacles), lo, hi, 1.3, textures)


def build_corridor(rng, textures, options) -> Scene:
    length, width, height = rng.uniform(20, 40), rng.uniform(1.8, 3.0), rng.uniform(2.5, 3.2)
    lo, hi = np.array([0.0, 0.0, -height]), np.array([length, width, 0.0])
    quads: list[Quad] = []
    obstacles: list[Box] = []
    _interior(rng, textures, options, lo, hi, quads)
    # Cabinets along the walls, leaving the middle 0.9 m free.
    mid = width / 2
    _furniture(
        rng,
        textures,
        options,
        lo,
        hi,
        int(rng.integers(6, 14)),
        quads,
        obstacles,
        keep_free_y=(mid - 0.45, mid + 0.45),
    )
    return Scene(SceneFamily.CORRIDOR, tuple(quads), tuple(obstacles), lo, hi, 1.4, textures)


def build_street(rng, textures, options) -> Scene:
    length = rng.uniform(60, 120)
    if options.street_length_m is not None:
        length = max(length, options.street_length_m)
    road = rng.uniform(8, 14)
    quads: list[Quad] = []
    obstacles: list[Box] = []
    centre = np.array([length / 2, 0.0, 0.0])
    _ground(rng, textures, options, centre, quads)
    # Facades: a row of buildings of random width and height on each side of the road.
    for side, y in ((-1, -road / 2), (1, road / 2)):
        x = -20.0
        while x < length + 20:
            w = rng.uniform(6, 18)
            h = rng.uniform(8, 25)
            depth = 8.0
            y0, y1 = (y - depth, y) if side < 0 else (y, y + depth)
            b_lo, b_hi = np.array([x, y0, -h]), np.array([x + w, y1, 0.0])
            tex, flat = _surface(rng, textures, options)
            quads.extend(box_quads(b_lo, b_hi, tex, _density(rng, 20, 60), flat))
            obstacles.append(Box(b_lo, b_hi))
            x += w + rng.uniform(0.0, 3.0)
    # Parked cars along both kerbs.
    for _ in range(int(rng.integers(6, 16))):
        x = rng.uniform(0, length)
        side = rng.choice([-1, 1])
        y0 = side * (road / 2 - 1.3) - 0.9  # car centre 1.3 m from the kerb, 1.8 m wide
        b_lo, b_hi = np.array([x, y0, -1.5]), np.array([x + 4.2, y0 + 1.8, 0.0])
        tex, flat = _surface(rng, textures, options)
        quads.extend(box_quads(b_lo, b_hi, tex, _density(rng, 60, 150), flat))
        obstacles.append(Box(b_lo, b_hi))
    _sky_box(rng, textures, centre, quads)
    bounds_lo = np.array([0.0, -road / 2, -STREET_CEILING_M])
    bounds_hi = np.array([length, road / 2, 0.0])
    return Scene(
        SceneFamily.STREET, tuple(quads), tuple(obstacles), bounds_lo, bounds_hi, 1.65, textures
    )


def build_open(rng, textures, options) -> Scene:
    extent = rng.uniform(30, 50)
    quads: list[Quad] = []
    obstacles: list[Box] = []
    _ground(rng, textures, options, np.zeros(3), quads)
    for _ in range(int(rng.integers(15, 35))):
        w, d = rng.uniform(0.5, 4.0, 2)
        h = rng.uniform(0.5, 6.0)
        x, y = rng.uniform(-extent + 2, extent - 6, 2)
        b_lo, b_hi = np.array([x, y, -h]), np.array([x + w, y + d, 0.0])
        tex, flat = _surface(rng, textures, options)
        quads.extend(box_quads(b_lo, b_hi, tex, _density(rng, 40, 200), flat))
        obstacles.append(Box(b_lo, b_hi))
    _sky_box(rng, textures, np.zeros(3), quads)
    bounds_lo = np.array([-extent, -extent, -OPEN_CEILING_M])
    bounds_hi = np.array([extent, extent, 0.0])
    return Scene(
        SceneFamily.OPEN, tuple(quads), tuple(obstacles), bounds_lo, bounds_hi, 1.6, textures
    )


BUILDERS = {
    SceneFamily.ROOM: build_room,
    SceneFamily.CORRIDOR: build_corridor,
    SceneFamily.STREET: build_street,
    SceneFamily.OPEN: build_open,
}


def build_scene(family: SceneFamily | str, textures: TextureLibrary, seed: int,
                options: SceneOptions | None = None) -> Scene:  # fmt: skip
    rng = np.random.default_rng(seed)
    return BUILDERS[SceneFamily(family)](rng, textures, options or SceneOptions())
