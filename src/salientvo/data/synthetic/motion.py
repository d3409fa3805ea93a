"""Camera motion through a scene, with TartanAir-like variety, never through geometry.

A path is simulated at ``SUBSTEPS`` steps per frame: the camera travels at the configured
speed along a heading that wanders (an Ornstein-Uhlenbeck turn rate) and steers towards
open space whenever the look-ahead point comes too close to an obstacle or a wall. The
viewing direction follows the heading plus kind-specific offsets:

* ``walk``: a smooth random walk, looking around (yaw ±50°, pitch ±15°);
* ``forward``: looking where it goes;
* ``rotation``: slow travel, large yaw and pitch swings;
* ``handheld``: forward, with a hand's high-frequency shake in position and rotation;
* ``driving``: along the street at car speed, camera at a fixed height, slow yaw.

The finished path is checked: every substep must keep ``clearance_m`` from geometry,
else the path is simulated again (seeded retries) and finally an error is raised.

Poses are camera-to-world in the scene's NED world (x north, y east, z down) with the
project's camera axes (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from salientvo.data.synthetic.scene import Scene

SUBSTEPS = 8
#: rotation from the camera axes (x right, y down, z forward) to NED body axes
#: (x forward, y right, z down): body = CAM_TO_BODY @ cam
CAM_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
MAX_ATTEMPTS = 20
STEER_CANDIDATES = 24
#: steering towards open space: time constant (s) and the fastest turn (rad/s)
STEER_TIME_S = 0.6
MAX_TURN_RATE = 1.2
#: on a street the camera starts at most this far from the centre line (metres)
LANE_OFFSET_M = 2.0
#: lane keeping: heading correction (rad) per metre off the lane
LANE_GAIN = 0.15


class NoPathError(RuntimeError):
    """No camera path of the asked length keeps the clearance in this scene."""


class MotionKind(StrEnum):
    WALK = "walk"
    FORWARD = "forward"
    ROTATION = "rotation"
    HANDHELD = "handheld"
    DRIVING = "driving"


#: default speeds (metres per second)
DEFAULT_SPEED_MPS = {
    MotionKind.WALK: 1.0,
    MotionKind.FORWARD: 1.2,
    MotionKind.ROTATION: 0.4,
    MotionKind.HANDHELD: 1.0,
    MotionKind.DRIVING: 8.0,
}


@dataclass(frozen=True)
class MotionConfig:
    kind: MotionKind = MotionKind.WALK
    #: metres per second; None takes the kind's default
    speed_mps: float | None = None
    fps: float = 10.0
    #: the camera keeps at least this distance to every surface (metres)
    clearance_m: float = 0.4
    #: mean turn rate of the wandering heading (radians per second)
    turn_rate: float = 0.5
    look_ahead_s: float = 1.5

    @property
    def speed(self) -> float:
        return (
            DEFAULT_SPEED_MPS[MotionKind(self.kind)] if self.speed_mps is None else self.speed_mps
        )


@dataclass(frozen=True)
class CameraPath:
    """A densely sampled camera path: ``SUBSTEPS`` samples per frame interval."""

    times: np.ndarray  # (K,) seconds
    positions: np.ndarray  # (K, 3) world (NED)
    angles: np.ndarray  # (K, 3) yaw, pitch, roll of the body (radians)
    fps: float

    @property
    def num_frames(self) -> int:
        return (len(self.times) - 1) // SUBSTEPS + 1

    def pose_at(self, time: float) -> np.ndarray:
        """4×4 ``T_world_cam`` at a time (linear interpolation of the dense samples)."""
        t = float(np.clip(time, self.times[0], self.times[-1]))
        i = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2))
        w = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        p = (1 - w) * self.positions[i] + w * self.positions[i + 1]
        a = (1 - w) * self.angles[i] + w * self.angles[i + 1]
        return _pose(p, a)

    def frame_poses(self) -> np.ndarray:
        """(N, 4, 4) ``T_world_cam`` of the frames."""
        idx = np.arange(0, len(self.times), SUBSTEPS)
        return np.stack([_pose(self.positions[i], self.angles[i]) for i in idx])

    def frame_time(self, frame: int) -> float:
        return float(self.times[frame * SUBSTEPS])


def body_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """NED body-to-world rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def _pose(position: np.ndarray, angles: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = body_rotation(*angles) @ CAM_TO_BODY
    T[:3, 3] = position
    return T


def _smooth_noise(rng: np.random.Generator, n: int, dt: float, frequency_hz: float) -> np.ndarray:
    """Zero-mean, unit-variance noise band-limited to about ``frequency_hz``."""
    width = max(1, round(1.0 / (frequency_hz * dt)))
    kernel = np.hanning(2 * width + 3)[1:-1]
    kernel /= np.sqrt((kernel * kernel).sum())  # unit variance for unit white noise
    white = rng.standard_normal(n + 2 * width)
    return np.convolve(white, kernel, mode="valid")[:n]


def _start(scene: Scene, rng: np.random.Generator, clearance: float, height: float) -> np.ndarray:
    lo = scene.bounds_lo + 2 * clearance
    hi = scene.bounds_hi - 2 * clearance
    if np.any(hi < lo):
        raise NoPathError(
            f"a clearance of {clearance} m leaves no room in the {scene.family} scene"
        )
    for _ in range(1000):
        p = rng.uniform(lo, hi)
        p[2] = -height
        if scene.family == "street":
            # Near the start of the street, in one of the two lanes.
            p[0] = lo[0] + rng.uniform(0.0, 0.15) * (hi[0] - lo[0])
            p[1] = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, LANE_OFFSET_M)
        if float(scene.clearance(p[None])[0]) > 2 * clearance:
            return p
    raise NoPathError(f"no free starting position found in the {scene.family} scene")


def _simulate(scene: Scene, cfg: MotionConfig, frames: int, rng: np.random.Generator) -> CameraPath:
    kind = MotionKind(cfg.kind)
    dt = 1.0 / (cfg.fps * SUBSTEPS)
    K = (frames - 1) * SUBSTEPS + 1
    speed = cfg.speed
    height = scene.camera_height_m
    p = _start(scene, rng, cfg.clearance_m, height)
    lane_y = float(p[1])
    heading = 0.0 if kind is MotionKind.DRIVING else float(rng.uniform(-np.pi, np.pi))
    turn = 0.0
    turn_rate = cfg.turn_rate * (0.15 if kind is MotionKind.DRIVING else 1.0)
    height_noise = _smooth_noise(rng, K, dt, 0.1)
    positions = np.zeros((K, 3))
    headings = np.zeros(K)
    for k in range(K):
        positions[k], headings[k] = p, heading
        # Ornstein-Uhlenbeck turn rate: wanders, returns to straight.
        turn += -turn * dt / 2.0 + turn_rate * np.sqrt(dt) * rng.standard_normal()
        if kind is MotionKind.DRIVING:
            # Lane keeping: head back towards the lane's line along the street.
            desired = -np.arctan(LANE_GAIN * (p[1] - lane_y))
            turn = (
                float(np.clip((desired - heading) / STEER_TIME_S, -MAX_TURN_RATE, MAX_TURN_RATE))
                + 0.2 * turn
            )
        direction = np.array([np.cos(heading), np.sin(heading), 0.0])
        ahead = p + direction * speed * cfg.look_ahead_s
        pace = 1.0
        if float(scene.clearance(ahead[None])[0]) < 2 * cfg.clearance_m:
            # Turn (at a bounded rate) towards open space, slowing down for sharp turns.
            desired = _steer(scene, p, heading, speed * cfg.look_ahead_s, kind)
            error = float(np.angle(np.exp(1j * (desired - heading))))
            turn = float(np.clip(error / STEER_TIME_S, -MAX_TURN_RATE, MAX_TURN_RATE))
            pace = 1.0 - 0.8 * min(1.0, abs(error) / np.pi)
        heading += turn * dt
        direction = np.array([np.cos(heading), np.sin(heading), 0.0])
        p = p + direction * speed * pace * dt
        if kind is not MotionKind.DRIVING:
            target_z = -height + 0.15 * height_noise[k]
            p[2] += (target_z - p[2]) * min(1.0, 2.0 * dt)
    angles = _orientations(kind, headings, dt, rng)
    if kind is MotionKind.HANDHELD:
        for axis in range(3):
            positions[:, axis] += 0.01 * _smooth_noise(rng, K, dt, 4.0)
    times = np.arange(K) * dt
    return CameraPath(times=times, positions=positions, angles=angles, fps=cfg.fps)


def _steer(scene: Scene, p: np.ndarray, heading: float, reach: float, kind: MotionKind) -> float:
    """The candidate heading with the most clearance ahead, preferring small turns."""
    offsets = np.linspace(-np.pi, np.pi, STEER_CANDIDATES, endpoint=False)
    if kind is MotionKind.DRIVING:
        offsets = offsets[np.abs(offsets) < np.pi / 3]
    cand = heading + offsets
    dirs = np.stack([np.cos(cand), np.sin(cand), np.zeros_like(cand)], axis=1)
    score = np.min(
        np.stack([scene.clearance(p + f * reach * dirs) for f in (0.25, 0.5, 1.0)]), axis=0
    )
    score = score - 0.1 * np.abs(offsets)
    return float(cand[int(np.argmax(score))])


def _orientations(kind: MotionKind, headings: np.ndarray, dt: float, rng) -> np.ndarray:
    K = len(headings)
    yaw = headings.copy()
    pitch = np.zeros(K)
    roll = np.zeros(K)
    if kind is MotionKind.WALK:
        yaw += np.radians(50) * _smooth_noise(rng, K, dt, 0.08) * 0.6
        pitch += np.radians(15) * _smooth_noise(rng, K, dt, 0.1) * 0.5
        roll += np.radians(3) * _smooth_noise(rng, K, dt, 0.2)
    elif kind is MotionKind.FORWARD:
        pitch += np.radians(4) * _smooth_noise(rng, K, dt, 0.2)
        roll += np.radians(2) * _smooth_noise(rng, K, dt, 0.3)
    elif kind is MotionKind.ROTATION:
        t = np.arange(K) * dt
        yaw += np.radians(80) * np.sin(2 * np.pi * 0.15 * t + rng.uniform(0, 6.28))
        pitch += np.radians(25) * _smooth_noise(rng, K, dt, 0.25)
        roll += np.radians(10) * _smooth_noise(rng, K, dt, 0.3)
    elif kind is MotionKind.HANDHELD:
        yaw += np.radians(1.5) * _smooth_noise(rng, K, dt, 5.0)
        pitch += np.radians(1.5) * _smooth_noise(rng, K, dt, 5.0) + np.radians(3) * _smooth_noise(
            rng, K, dt, 0.2
        )
        roll += np.radians(1.0) * _smooth_noise(rng, K, dt, 5.0)
    elif kind is MotionKind.DRIVING:
        pitch += np.radians(0.5) * _smooth_noise(rng, K, dt, 1.0)
    return np.stack([yaw, pitch, roll], axis=1)


def generate_path(scene: Scene, config: MotionConfig, frames: int, seed: int) -> CameraPath:
    """A seeded camera path of ``frames`` frames that keeps ``clearance_m`` from geometry."""
    if frames < 1:
        raise ValueError(f"frames must be positive, got {frames}")
    rng = np.random.default_rng(seed)
    for _ in range(MAX_ATTEMPTS):
        path = _simulate(scene, config, frames, rng)
        if float(scene.clearance(path.positions).min()) >= config.clearance_m:
            return path
    raise NoPathError(
        f"could not find a {frames}-frame '{config.kind}' path keeping {config.clearance_m} m "
        f"of clearance in this {scene.family} scene; lower the speed or the frame count"
    )
