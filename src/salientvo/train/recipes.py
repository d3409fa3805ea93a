"""Training recipes: the network architecture and the settings of every stage.

``paper`` has the paper's numbers (and what it inherits from DPVO); ``small`` trains the
shipped CPU model on 2 CPU cores; ``micro`` runs in minutes, for tests. ``small`` and
``micro`` are derived from ``paper`` with :func:`dataclasses.replace`, never copied. The
settings classes are in :mod:`salientvo.train.config`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace

from salientvo.nn.config import CPU_NETWORK, PAPER_NETWORK, NetworkConfig
from salientvo.train.config import (
    HomographyStageConfig,
    OptimConfig,
    PoseStageConfig,
    ScaleSwitchConfig,
    SubStage,
)
from salientvo.vo.config import CPU_PRESET


@dataclass(frozen=True)
class Recipe:
    name: str
    network: NetworkConfig
    feature: HomographyStageConfig
    flow: HomographyStageConfig
    pose: PoseStageConfig
    refine: PoseStageConfig

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True, default=str)


def _paper() -> Recipe:
    feature = HomographyStageConfig(optim=OptimConfig(steps=100_000, lr=1e-4, batch_size=16))
    flow = replace(
        feature, sub_stage=SubStage.FLOW, optim=OptimConfig(steps=20_000, lr=5e-5, batch_size=4)
    )
    pose = PoseStageConfig(optim=OptimConfig(steps=240_000, lr=8e-5))
    refine = replace(
        pose,
        optim=OptimConfig(steps=60_000, lr=2e-6),
        clip=replace(pose.clip, max_pose_distance=8.0),
        num_salient=60,
        num_random=20,
    )
    return Recipe("paper", PAPER_NETWORK, feature, flow, pose, refine)


PAPER_RECIPE = _paper()


def _small() -> Recipe:
    """The shipped CPU model: the CPU network at 320×240, shorter clips, fewer patches."""
    p = PAPER_RECIPE
    homography = replace(p.feature.homography, height=192, width=256, frames=4)
    feature = replace(
        p.feature,
        optim=replace(p.feature.optim, steps=1500, batch_size=2, lr=3e-4, checkpoint_every=100),
        homography=homography,
        num_salient=48,
        num_random=16,
        nms_radius=1,
    )
    flow = replace(
        p.flow,
        optim=replace(p.flow.optim, steps=600, batch_size=1, lr=2e-4, checkpoint_every=50),
        homography=homography,
        num_salient=48,
        num_random=16,
        nms_radius=1,
        iterations=6,
    )
    clip = replace(p.pose.clip, frames=8, height=240, width=320)
    pose = replace(
        p.pose,
        optim=replace(p.pose.optim, steps=2400, lr=2e-4, checkpoint_every=50),
        clip=clip,
        updates=10,
        init_frames=5,
        # From the first update: its δ (identity poses, fresh hidden state) is what the
        # odometry's static-start probe reads; unsupervised, it shrank within 150 steps.
        loss_from_update=0,
        num_random=32,
        nms_radius=1,
        patch_lifetime=CPU_PRESET.patch_lifetime,
        scale_switch=ScaleSwitchConfig(window=150, min_relative_decrease=0.05, max_fraction=0.5),
        validate_every=200,
        validation_frames=40,
    )
    refine = replace(
        pose,
        optim=replace(pose.optim, steps=200, lr=2e-5),
        clip=replace(clip, max_pose_distance=p.refine.clip.max_pose_distance),
        num_salient=24,
        num_random=8,
    )
    return Recipe("small", CPU_NETWORK, feature, flow, pose, refine)


SMALL_RECIPE = _small()


def _micro() -> Recipe:
    """Minutes per stage on a CPU: for tests and the ablation."""
    s = SMALL_RECIPE
    network = replace(s.network, feature_dim=32, context_dim=64, encoder_width=8)
    homography = replace(s.feature.homography, height=96, width=128, frames=3)
    feature = replace(
        s.feature,
        optim=replace(s.feature.optim, steps=40, checkpoint_every=10),
        homography=homography,
        num_salient=16,
        num_random=8,
    )
    flow = replace(
        s.flow,
        optim=replace(s.flow.optim, steps=20, batch_size=2, checkpoint_every=10),
        homography=homography,
        num_salient=16,
        num_random=8,
        iterations=3,
    )
    clip = replace(s.pose.clip, frames=6, height=96, width=128)
    pose = replace(
        s.pose,
        optim=replace(s.pose.optim, steps=20, batch_size=2, checkpoint_every=5),
        clip=clip,
        updates=6,
        init_frames=4,
        num_random=16,
        scale_switch=ScaleSwitchConfig(window=5, min_relative_decrease=0.05, max_fraction=0.5),
        validate_every=10,
        validation_frames=12,
    )
    refine = replace(
        pose,
        optim=replace(pose.optim, steps=10),
        clip=replace(clip, max_pose_distance=s.refine.clip.max_pose_distance),
        num_salient=12,
        num_random=4,
    )
    return Recipe("micro", network, feature, flow, pose, refine)


MICRO_RECIPE = _micro()


def with_seed(recipe: Recipe, seed: int) -> Recipe:
    """The recipe with every stage's training seed (sample order, patches, augmentation and
    a random network's initialisation) set to ``seed``."""

    def seeded(stage):
        return replace(stage, optim=replace(stage.optim, seed=seed))

    return replace(
        recipe,
        feature=seeded(recipe.feature),
        flow=seeded(recipe.flow),
        pose=seeded(recipe.pose),
        refine=seeded(recipe.refine),
    )


RECIPES: dict[str, Recipe] = {r.name: r for r in (PAPER_RECIPE, SMALL_RECIPE, MICRO_RECIPE)}
