"""Experimental training recipes: variants of ``small`` that were tried and not shipped.

Each is derived from a maintained recipe (:mod:`salientvo.train.recipes`) with
:func:`dataclasses.replace`; the records of what they gave are in docs/experiments/. They
are not in ``salientvo train --recipe``: run one with ``experiments/train_experimental.py``.
"""

from __future__ import annotations

from dataclasses import replace

from salientvo.train.config import Encoder, PerturbedStart, PhotoFlowConfig, PoseLossConfig
from salientvo.train.losses import PoseLossForm
from salientvo.train.recipes import SMALL_RECIPE, Recipe
from salientvo.vo.config import CPU_PRESET


def _small_extend() -> Recipe:
    """A second `small` pose stage, started from a finished one (``--init``) on a larger
    set of sequences: half the peak learning rate, half the steps. Its other stages are
    `small`'s."""
    s = SMALL_RECIPE
    pose = replace(
        s.pose,
        optim=replace(s.pose.optim, steps=s.pose.optim.steps // 2, lr=s.pose.optim.lr / 2),
    )
    return replace(s, name="small-extend", pose=pose)


SMALL_EXTEND_RECIPE = _small_extend()


def _small_prior() -> Recipe:
    """`small-extend` with the unroll's new frames started at the CPU odometry preset's
    motion-model prediction (its damping factors) instead of the previous pose: training
    sees the initial errors the odometry has at inference. Refining likewise."""
    s = SMALL_EXTEND_RECIPE
    prior = {
        "translation_damping": CPU_PRESET.translation_damping,
        "rotation_damping": CPU_PRESET.rotation_damping,
    }
    pose, refine = replace(s.pose, **prior), replace(s.refine, **prior)
    return replace(s, name="small-prior", pose=pose, refine=refine)


SMALL_PRIOR_RECIPE = _small_prior()


def _small_photoflow() -> Recipe:
    """`small` with five times the flow pre-training (3,000 steps: it was still improving
    at 600), half the pose steps, and the flow term on photos kept in the pose and refining
    stages (:class:`PhotoFlowConfig`), so that pose training on rendered sequences does not
    undo what the photos taught."""
    s = SMALL_RECIPE
    flow = replace(s.flow, optim=replace(s.flow.optim, steps=5 * s.flow.optim.steps))
    photo_flow = PhotoFlowConfig(stage=flow, weight=1.0)
    # Half `small`'s pose steps: it starts from a better flow, and pose training on the
    # rendered sequences is what drifts from the real photos.
    pose_optim = replace(s.pose.optim, steps=s.pose.optim.steps // 2)
    pose = replace(s.pose, optim=pose_optim, photo_flow=photo_flow)
    refine = replace(s.refine, photo_flow=photo_flow)
    return replace(s, name="small-photoflow", flow=flow, pose=pose, refine=refine)


SMALL_PHOTOFLOW_RECIPE = _small_photoflow()

#: clip frames within this many of the sequence's mean steps of each other: in practice the
#: next frame or the one after it (see :func:`_small_near`)
NEAR_CLIP_POSE_DISTANCE = 1.0


def _small_near() -> Recipe:
    """`small` with clips of nearby frames in pose training and refining.

    The renderer's sequences turn 2-7 degrees a frame (median per sequence; TartanAir's
    hospital about 1), so clips whose frames are up to 8.5 mean steps apart (the paper's
    setting, on TartanAir) put most of their edges beyond the correlation's reach: at
    320×240 the median true flow between consecutive clip frames is 7 feature pixels and
    21 between the other pairs of a clip, against 2.7 and 9 with this recipe. The pose loss
    cannot be lowered through flow the network cannot see, and in the first 100 steps the
    network learns to predict δ ≈ 0 instead (`salientvo.eval.flow`,
    docs/experiments/pose-training-erases-flow.md).
    """
    s = SMALL_RECIPE
    pose_clip = replace(s.pose.clip, max_pose_distance=NEAR_CLIP_POSE_DISTANCE)
    refine_clip = replace(s.refine.clip, max_pose_distance=NEAR_CLIP_POSE_DISTANCE)
    pose = replace(s.pose, clip=pose_clip)
    refine = replace(s.refine, clip=refine_clip)
    return replace(s, name="small-near", pose=pose, refine=refine)


SMALL_NEAR_RECIPE = _small_near()

#: pose steps of `small-disturbed`: what about an hour of 2 CPU cores fits (about 3.4 s a
#: step from the disturbed start)
DISTURBED_POSE_STEPS = 900
DISTURBED_REFINE_STEPS = 100


def _small_disturbed() -> Recipe:
    """`small` with the unroll's poses started at the disturbed ground truth
    (:class:`PerturbedStart`) in pose training and refining, and shorter stages.

    From `small`'s identity start, 100 pose steps erase the flow pre-training taught (a
    4-pixel displacement is left at 4.9 pixels after 8 updates, against 0.31 before): the
    network learns the clip's motion from its context and edges, which that start makes
    predictable, and the scale alignment rewards a tiny motion in the right direction.
    From the disturbed start the error each update must remove is random; after 200 steps
    the same displacement ends at 0.57 pixels (docs/experiments/disturbed-start.md).
    """
    s = SMALL_RECIPE
    start = PerturbedStart()
    pose = replace(s.pose, start=start, optim=replace(s.pose.optim, steps=DISTURBED_POSE_STEPS))
    refine = replace(
        s.refine, start=start, optim=replace(s.refine.optim, steps=DISTURBED_REFINE_STEPS)
    )
    return replace(s, name="small-disturbed", pose=pose, refine=refine)


SMALL_DISTURBED_RECIPE = _small_disturbed()

#: share of the flow pre-training's edges that `small-calibrated` starts beyond reach: in
#: the odometry about half of the edges are 4 pixels or more off
#: (docs/experiments/confidence-calibration.md)
CALIBRATED_FAR_FRACTION = 0.5


def _small_calibrated() -> Recipe:
    """`small-disturbed` with half of the flow pre-training's edges started beyond the
    correlation's reach (:attr:`HomographyStageConfig.far_fraction`), so that the
    confidence learns to reject what δ cannot correct.

    With a perfect judge of its δ (confidence zeroed where δ misses the truth by more than
    a pixel) the flow pre-training's network beats the shipped model in the odometry on
    4 of 6 tuning sequences; with its own confidence it is 2.4 times worse: most of the
    odometry's edges start 8 pixels or more off, and there it keeps a third of full
    confidence (docs/experiments/confidence-calibration.md)."""
    s = SMALL_DISTURBED_RECIPE
    flow = replace(s.flow, far_fraction=CALIBRATED_FAR_FRACTION)
    return replace(s, name="small-calibrated", flow=flow)


SMALL_CALIBRATED_RECIPE = _small_calibrated()


#: the paper's pose-stage learning rate
PAPER_POSE_LR = 8e-5
FAST_POSE_STEPS = 300


def _fast_control() -> Recipe:
    """`small`'s pose stage with every speed option of benchmarks/bench_train.py (frozen
    encoders, 6-frame clips from 4 frames with 8 updates, the loss from the 3rd update with
    the two before it without gradient, edges |i − j| ≤ 3, 24 patches: 4.8× `small`'s pose
    steps per hour), the paper's learning rate, and
    the disturbed start with a quarter of identity starts; the paper's loss. The control
    of `fast-anchored`."""
    p = SMALL_RECIPE.pose
    pose = replace(
        p,
        optim=replace(p.optim, steps=FAST_POSE_STEPS, lr=PAPER_POSE_LR),
        clip=replace(p.clip, frames=6),
        init_frames=4,
        updates=8,
        loss_from_update=2,
        no_grad_before_loss=True,
        patch_lifetime=4,
        num_random=24,
        frozen_encoders=(Encoder.MATCHING, Encoder.CONTEXT),
        start=PerturbedStart(identity_share=0.25),
    )
    return replace(SMALL_RECIPE, name="fast-control", pose=pose)


FAST_CONTROL_RECIPE = _fast_control()


def _fast_anchored() -> Recipe:
    """`fast-control` with the loss's corrections: the scale inside the autograd graph,
    DPVO's split of translation and rotation, the epipolar term (weight 0.1) and DPVO's
    ±0.01 clamp of the heads' gradients."""
    c = FAST_CONTROL_RECIPE.pose
    loss = PoseLossConfig(differentiable_scale=True, form=PoseLossForm.SPLIT, epipolar_weight=0.1)
    pose = replace(c, loss=loss, head_grad_clip=0.01)
    return replace(FAST_CONTROL_RECIPE, name="fast-anchored", pose=pose)


FAST_ANCHORED_RECIPE = _fast_anchored()


#: pose and refining steps of `long-anchored`: about an hour of one CPU thread per run for
#: the pose stage, two runs side by side
LONG_POSE_STEPS = 3000
LONG_REFINE_STEPS = 300
LONG_CHECKPOINT_EVERY = 250


def _long_anchored() -> Recipe:
    """`fast-anchored` for ten times the steps, and a refining stage with the same loss,
    start and speed options: the salient and random patch counts of `small`'s refining, its
    learning rate and clip spacing. The candidate for the next shipped model."""
    a = FAST_ANCHORED_RECIPE.pose
    r = SMALL_RECIPE.refine
    pose = replace(
        a,
        optim=replace(a.optim, steps=LONG_POSE_STEPS, checkpoint_every=LONG_CHECKPOINT_EVERY),
    )
    refine = replace(
        pose,
        optim=replace(r.optim, steps=LONG_REFINE_STEPS, checkpoint_every=LONG_CHECKPOINT_EVERY),
        clip=replace(pose.clip, max_pose_distance=r.clip.max_pose_distance),
        num_salient=r.num_salient,
        num_random=r.num_random,
    )
    return replace(FAST_ANCHORED_RECIPE, name="long-anchored", pose=pose, refine=refine)


LONG_ANCHORED_RECIPE = _long_anchored()


#: pose steps of the `long-*-tune` recipes: a continuation of a finished `long-anchored`
#: run (``--init``), two runs side by side in about 10 minutes each
TUNE_POSE_STEPS = 300
#: weight of the consistency term in `long-consistent-tune` (the epipolar term's)
CONSISTENCY_WEIGHT = 0.1


def _long_tune(name: str, consistency_weight: float) -> Recipe:
    """`long-anchored`'s pose stage for ``TUNE_POSE_STEPS`` more steps, with the consistency
    term at ``consistency_weight`` (:func:`salientvo.train.losses.consistency_loss`)."""
    a = LONG_ANCHORED_RECIPE.pose
    loss = replace(a.loss, consistency_weight=consistency_weight)
    pose = replace(a, loss=loss, optim=replace(a.optim, steps=TUNE_POSE_STEPS))
    return replace(LONG_ANCHORED_RECIPE, name=name, pose=pose)


#: the control: the same continuation without the consistency term
LONG_ANCHORED_TUNE_RECIPE = _long_tune("long-anchored-tune", 0.0)
LONG_CONSISTENT_TUNE_RECIPE = _long_tune("long-consistent-tune", CONSISTENCY_WEIGHT)


#: flow pre-training steps of `long-flow`: ten times `small`'s, a few hours of one thread
LONG_FLOW_STEPS = 10 * SMALL_RECIPE.flow.optim.steps


def _long_flow() -> Recipe:
    """`long-anchored` after ten times `small`'s flow pre-training: the self-supervised
    stage is what teaches δ its precision, and the anchored pose loss keeps it
    (docs/experiments/sub-pixel-error.md)."""
    a = LONG_ANCHORED_RECIPE
    flow = replace(
        a.flow,
        optim=replace(a.flow.optim, steps=LONG_FLOW_STEPS, checkpoint_every=LONG_CHECKPOINT_EVERY),
    )
    return replace(a, name="long-flow", flow=flow)


LONG_FLOW_RECIPE = _long_flow()


def _long_flow_photo() -> Recipe:
    """`long-flow` with the flow pre-training's homography loss on the photos kept in the
    pose and refining stages (weight 1, as `small-photoflow`): the pose stage sharpens the
    rendered scenes' flow but blunts a real clip's (docs/experiments/keyframe-connectivity.md,
    the epipolar audit along the stages); the photos' term is to keep the real-image flow."""
    r = LONG_FLOW_RECIPE
    photo_flow = PhotoFlowConfig(stage=r.flow, weight=1.0)
    pose = replace(r.pose, photo_flow=photo_flow)
    refine = replace(r.refine, photo_flow=photo_flow)
    return replace(r, name="long-flow-photo", pose=pose, refine=refine)


LONG_FLOW_PHOTO_RECIPE = _long_flow_photo()

#: flow steps of the `mid-flow*` recipes (twice `small`'s; from trained weights with
#: ``pretrain --flow-only``) and their pose steps: two runs side by side in under an hour
MID_FLOW_STEPS = 2 * SMALL_RECIPE.flow.optim.steps
MID_POSE_STEPS = 600
MID_CHECKPOINT_EVERY = 100


def _mid(recipe: Recipe, name: str) -> Recipe:
    """``recipe`` with `MID_FLOW_STEPS` of flow pre-training and `MID_POSE_STEPS` pose steps."""
    flow = replace(
        recipe.flow,
        optim=replace(
            recipe.flow.optim, steps=MID_FLOW_STEPS, checkpoint_every=MID_CHECKPOINT_EVERY
        ),
    )
    pose = replace(
        recipe.pose,
        optim=replace(
            recipe.pose.optim, steps=MID_POSE_STEPS, checkpoint_every=MID_CHECKPOINT_EVERY
        ),
    )
    if recipe.pose.photo_flow is not None:
        pose = replace(pose, photo_flow=replace(recipe.pose.photo_flow, stage=flow))
    return replace(recipe, name=name, flow=flow, pose=pose)


#: `long-flow` and `long-flow-photo` at a fifth of the flow and pose steps: the photo
#: term's effect on the real-image flow in about an hour of two threads, from one start
MID_FLOW_RECIPE = _mid(LONG_FLOW_RECIPE, "mid-flow")
MID_FLOW_PHOTO_RECIPE = _mid(LONG_FLOW_PHOTO_RECIPE, "mid-flow-photo")
#: weight of the photo term in `mid-flow-photo-light`
LIGHT_PHOTO_WEIGHT = 0.3


def _mid_flow_photo_light() -> Recipe:
    """`mid-flow-photo` with the photo term at `LIGHT_PHOTO_WEIGHT`: does a lighter term keep
    the real-image flow and give back the rendered scenes' confidence?"""
    r = MID_FLOW_PHOTO_RECIPE
    assert r.pose.photo_flow is not None
    photo_flow = replace(r.pose.photo_flow, weight=LIGHT_PHOTO_WEIGHT)
    pose = replace(r.pose, photo_flow=photo_flow)
    return replace(r, name="mid-flow-photo-light", pose=pose)


MID_FLOW_PHOTO_LIGHT_RECIPE = _mid_flow_photo_light()


#: pose steps of `long-flow-confidence` (the Σ head alone: a fraction of a full step's cost)
CONFIDENCE_POSE_STEPS = 1000
#: its learning rate over the anchored stages': one linear layer moves, nothing it feeds
#: but Σ, so it may move faster
CONFIDENCE_LR_FACTOR = 10.0


def _long_flow_confidence() -> Recipe:
    """`long-flow`'s pose and refining stages training the confidence head alone, from a
    finished flow pre-training (``--init``): δ and the features stay as the
    self-supervised stage left them (on hospital, the nearest to the true epipolar lines
    any stage gave), and the pose loss teaches only which edges to trust
    (docs/experiments/classical-front-end.md: the confidence-weighted error is the gap)."""
    r = LONG_FLOW_RECIPE
    pose = replace(
        r.pose,
        confidence_only=True,
        optim=replace(
            r.pose.optim,
            steps=CONFIDENCE_POSE_STEPS,
            checkpoint_every=250,
            lr=CONFIDENCE_LR_FACTOR * r.pose.optim.lr,
        ),
    )
    refine = replace(
        r.refine,
        confidence_only=True,
        optim=replace(r.refine.optim, lr=CONFIDENCE_LR_FACTOR * r.refine.optim.lr),
    )
    return replace(r, name="long-flow-confidence", pose=pose, refine=refine)


LONG_FLOW_CONFIDENCE_RECIPE = _long_flow_confidence()

#: feature pixels of `long-flow-confidence-oriented`'s structure tensor (5: 20 image pixels,
#: about the 21-pixel window the classical front end orients its Σ with)
ORIENTATION_FOOTPRINT = 5


def _long_flow_confidence_oriented() -> Recipe:
    """`long-flow-confidence` with Σ on the axes of the image's structure tensor: the
    confidence head learns a weight across and one along each patch's strongest gradient
    (docs/experiments/classical-front-end.md: oriented, the classical front end's failed
    hospital trials disappear)."""
    r = LONG_FLOW_CONFIDENCE_RECIPE
    network = replace(r.network, orientation_footprint=ORIENTATION_FOOTPRINT)
    return replace(r, name="long-flow-confidence-oriented", network=network)


LONG_FLOW_CONFIDENCE_ORIENTED_RECIPE = _long_flow_confidence_oriented()


#: flow steps of `long-flow-near` (a continuation of a finished flow pre-training)
NEAR_FLOW_STEPS = 2000
#: its share of edges starting near their truth, and how near (feature pixels per axis)
NEAR_FRACTION = 0.5
NEAR_DISPLACEMENT_PX = 1.0


def _long_flow_near() -> Recipe:
    """`long-flow-photo`'s flow sub-stage continued (``pretrain --flow-only --init``) with
    half of the edges starting within a pixel of their truth: the odometry's edges into a
    new frame start there, with no hidden state, and the network's first δ moved them
    farther off their epipolar lines on real video where Lucas-Kanade's landed on them
    (docs/experiments/oriented-confidence.md)."""
    r = LONG_FLOW_PHOTO_RECIPE
    flow = replace(
        r.flow,
        near_fraction=NEAR_FRACTION,
        near_displacement_px=NEAR_DISPLACEMENT_PX,
        optim=replace(r.flow.optim, steps=NEAR_FLOW_STEPS),
    )
    return replace(r, name="long-flow-near", flow=flow)


LONG_FLOW_NEAR_RECIPE = _long_flow_near()


def _long_flow_near_norm() -> Recipe:
    """`long-flow-near` with δ trained by the length of its error instead of eq. 7's
    confidence-weighted squared error, whose gradient (2 w e) vanishes with the error: on
    the odometry's edges the network's δ settles 0.16-0.17 feature px off the epipolar
    lines on hospital after two updates, Lucas-Kanade's 0.03 (docs/experiments/
    near-start-flow.md)."""
    r = LONG_FLOW_NEAR_RECIPE
    return replace(r, name="long-flow-near-norm", flow=replace(r.flow, delta_loss="norm"))


LONG_FLOW_NEAR_NORM_RECIPE = _long_flow_near_norm()

#: `long-flow-near-late`: updates per sample, the later ones' weight and the steps
LATE_ITERATIONS = 8
LATE_ITERATION_GAMMA = 0.8
LATE_FLOW_STEPS = 1000


def _long_flow_near_late() -> Recipe:
    """`long-flow-near` with 8 updates per sample (6 before) and the later ones weighing
    more (γ = 0.8: the last 4.8× the first), continued from a finished `long-flow-near`
    run: from a true start the error dips to 0.11 px at the third update and rises to 0.13
    by the eighth, on rendered pairs and the pre-training's own samples alike
    (docs/experiments/homography-floor.md)."""
    r = LONG_FLOW_NEAR_RECIPE
    flow = replace(
        r.flow,
        iterations=LATE_ITERATIONS,
        iteration_gamma=LATE_ITERATION_GAMMA,
        optim=replace(r.flow.optim, steps=LATE_FLOW_STEPS),
    )
    return replace(r, name="long-flow-near-late", flow=flow)


LONG_FLOW_NEAR_LATE_RECIPE = _long_flow_near_late()


EXPERIMENTAL_RECIPES: dict[str, Recipe] = {
    r.name: r
    for r in (
        SMALL_EXTEND_RECIPE,
        SMALL_PRIOR_RECIPE,
        SMALL_PHOTOFLOW_RECIPE,
        SMALL_NEAR_RECIPE,
        SMALL_DISTURBED_RECIPE,
        SMALL_CALIBRATED_RECIPE,
        FAST_CONTROL_RECIPE,
        FAST_ANCHORED_RECIPE,
        LONG_ANCHORED_RECIPE,
        LONG_ANCHORED_TUNE_RECIPE,
        LONG_CONSISTENT_TUNE_RECIPE,
        LONG_FLOW_RECIPE,
        LONG_FLOW_PHOTO_RECIPE,
        MID_FLOW_RECIPE,
        MID_FLOW_PHOTO_RECIPE,
        MID_FLOW_PHOTO_LIGHT_RECIPE,
        LONG_FLOW_CONFIDENCE_RECIPE,
        LONG_FLOW_CONFIDENCE_ORIENTED_RECIPE,
        LONG_FLOW_NEAR_RECIPE,
        LONG_FLOW_NEAR_NORM_RECIPE,
        LONG_FLOW_NEAR_LATE_RECIPE,
    )
}
