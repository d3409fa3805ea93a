"""Tiny training data the tests make themselves: photos and rendered sequences."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import skimage.data

from salientvo.data.images import write_png
from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence

PHOTO_NAMES = ("astronaut", "coffee", "chelsea", "rocket")


@pytest.fixture(scope="session")
def photo_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("photos")
    for name in PHOTO_NAMES:
        write_png(folder / f"{name}.png", np.ascontiguousarray(getattr(skimage.data, name)()))
    return folder


def _render(root: Path, name: str, seed: int, scene: SceneFamily, kind: MotionKind) -> None:
    config = SynthConfig(
        frames=24,
        seed=seed,
        scene=scene,
        motion=MotionConfig(kind=kind),
        width=128,
        height=96,
        supersample=1,
        texture_count=8,
    )
    render_sequence(config, root / name)


@pytest.fixture(scope="session")
def sequence_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two training sequences and one held-out validation sequence, without depth files
    (pose-only training must not need them)."""
    root = tmp_path_factory.mktemp("sequences")
    _render(root / "train", "a_room", 11, SceneFamily.ROOM, MotionKind.WALK)
    _render(root / "train", "b_corridor", 12, SceneFamily.CORRIDOR, MotionKind.FORWARD)
    _render(root / "val", "c_room", 13, SceneFamily.ROOM, MotionKind.HANDHELD)
    for depth in root.rglob("depth_left"):
        shutil.rmtree(depth)
    assert not list(root.rglob("*depth*"))
    return root
