"""Training recipes: the network architecture and the settings of every stage.

``paper`` has the paper's numbers (and what it inherits from DPVO); ``small`` trains the
shipped CPU model on 2 CPU cores; ``finetune`` adapts a trained model to a user's posed
recordings; ``micro`` runs in minutes, for tests. ``small`` and
``micro`` are derived from ``paper`` with :func:`dataclasses.replace`, never copied. The
settings classes are in :mod:`salientvo.train.config`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace

from salientvo.nn.config import CPU_NETWORK, PAPER_NETWORK, NetworkConfig
from salientvo.train.config import (
    Encoder,
    HomographyStageConfig,
    OptimConfig,
    PerturbedStart,
    PoseLossConfig,
    PoseStageConfig,
    ScaleSwitchConfig,
    SubStage,
)
from salientvo.train.losses import PoseLossForm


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


#: DPVO's clamp of the gradient reaching the δ and Σ heads
DPVO_HEAD_GRAD_CLIP = 0.01
#: weight of the epipolar term where a recipe uses it
ANCHOR_WEIGHT = 0.1
#: share of clips started at the identity where a recipe uses the disturbed start
IDENTITY_START_SHARE = 0.25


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


#: the unroll's patch lifetime in `small` and the recipes derived from it: the CPU preset's
#: when the recipe was set (model v3's odometry), kept as the recipes' own setting so that
#: a change of the preset's graph does not change what any of them trains.
SMALL_PATCH_LIFETIME = 8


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
        patch_lifetime=SMALL_PATCH_LIFETIME,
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


#: fine-tuning: a tenth of `small`'s pose learning rate, a few hundred steps
FINETUNE_POSE_LR = 2e-5
FINETUNE_POSE_STEPS = 300
FINETUNE_REFINE_STEPS = 100


def _finetune() -> Recipe:
    """Adapting a trained model (``--init shipped`` or given weights) to a user's camera and
    scenes from a few hundred clips of their posed recordings: `small`'s stages with a
    small learning rate, the matching encoder kept as it is, the disturbed start (a quarter
    of the clips from the identity) and the loss that keeps the flow (the scale inside the
    autograd graph, DPVO's split of translation and rotation, the epipolar term, DPVO's
    head gradient clamp; docs/experiments/anchored-pose-loss.md). Measured on the shipped
    model (docs/benchmarks.md, "Fine-tuning the shipped model"): it does not restore the flow
    correction that model lacks, and costs accuracy elsewhere: evaluate on held-out
    recordings of your camera before using the result."""
    s = SMALL_RECIPE
    loss = PoseLossConfig(
        differentiable_scale=True, form=PoseLossForm.SPLIT, epipolar_weight=ANCHOR_WEIGHT
    )

    def adapted(stage: PoseStageConfig, steps: int) -> PoseStageConfig:
        return replace(
            stage,
            optim=replace(stage.optim, steps=steps, lr=FINETUNE_POSE_LR, checkpoint_every=50),
            loss=loss,
            head_grad_clip=DPVO_HEAD_GRAD_CLIP,
            frozen_encoders=(Encoder.MATCHING,),
            start=PerturbedStart(identity_share=IDENTITY_START_SHARE),
            validate_every=100,
        )

    pose = adapted(s.pose, FINETUNE_POSE_STEPS)
    refine = adapted(s.refine, FINETUNE_REFINE_STEPS)
    return replace(s, name="finetune", pose=pose, refine=refine)


FINETUNE_RECIPE = _finetune()

RECIPES: dict[str, Recipe] = {
    r.name: r for r in (PAPER_RECIPE, SMALL_RECIPE, FINETUNE_RECIPE, MICRO_RECIPE)
}
