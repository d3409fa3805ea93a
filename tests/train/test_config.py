from dataclasses import replace

import pytest

from salientvo.train.config import (
    DISTURBED_POSE_STEPS,
    DISTURBED_REFINE_STEPS,
    NEAR_CLIP_POSE_DISTANCE,
    RECIPES,
    SMALL_DISTURBED_RECIPE,
    SMALL_EXTEND_RECIPE,
    SMALL_NEAR_RECIPE,
    SMALL_PHOTOFLOW_RECIPE,
    SMALL_PRIOR_RECIPE,
    SMALL_RECIPE,
    PerturbedStart,
    PhotoFlowConfig,
)


def test_recipes_are_keyed_by_their_names():
    names = {
        "paper",
        "small",
        "small-extend",
        "small-prior",
        "small-photoflow",
        "small-near",
        "small-disturbed",
        "small-calibrated",
        "micro",
    }
    assert set(RECIPES) == names
    assert all(recipe.name == name for name, recipe in RECIPES.items())


def test_small_extend_differs_from_small_only_in_the_pose_schedule():
    small, extend = SMALL_RECIPE, SMALL_EXTEND_RECIPE
    assert extend.pose.optim.steps == small.pose.optim.steps // 2
    assert extend.pose.optim.lr == small.pose.optim.lr / 2
    same_optim = replace(extend.pose.optim, steps=small.pose.optim.steps, lr=small.pose.optim.lr)
    assert replace(extend.pose, optim=same_optim) == small.pose
    assert (extend.network, extend.feature, extend.flow, extend.refine) == (
        small.network,
        small.feature,
        small.flow,
        small.refine,
    )


def test_small_near_differs_from_small_only_in_its_clips():
    small, near = SMALL_RECIPE, SMALL_NEAR_RECIPE
    for stage in ("pose", "refine"):
        config = getattr(near, stage)
        assert config.clip.max_pose_distance == NEAR_CLIP_POSE_DISTANCE
        assert getattr(small, stage).clip.max_pose_distance > NEAR_CLIP_POSE_DISTANCE
        same_clip = replace(
            config.clip, max_pose_distance=getattr(small, stage).clip.max_pose_distance
        )
        assert replace(config, clip=same_clip) == getattr(small, stage)
    assert (near.network, near.feature, near.flow) == (small.network, small.feature, small.flow)


def test_small_disturbed_differs_from_small_only_in_its_start_and_steps():
    small, disturbed = SMALL_RECIPE, SMALL_DISTURBED_RECIPE
    assert small.pose.start is None and small.refine.start is None
    for stage, steps in (("pose", DISTURBED_POSE_STEPS), ("refine", DISTURBED_REFINE_STEPS)):
        config = getattr(disturbed, stage)
        assert config.start == PerturbedStart()
        assert config.optim.steps == steps
        original = getattr(small, stage)
        undone = replace(
            config, start=None, optim=replace(config.optim, steps=original.optim.steps)
        )
        assert undone == original
    assert (disturbed.network, disturbed.feature, disturbed.flow) == (
        small.network,
        small.feature,
        small.flow,
    )


def test_small_prior_differs_from_small_extend_only_in_the_motion_prior():
    extend, prior = SMALL_EXTEND_RECIPE, SMALL_PRIOR_RECIPE
    for stage in ("pose", "refine"):
        config = getattr(prior, stage)
        assert config.translation_damping > 0 and config.rotation_damping > 0
        plain = replace(config, translation_damping=0.0, rotation_damping=0.0)
        assert plain == getattr(extend, stage)
    assert (prior.network, prior.feature, prior.flow) == (
        extend.network,
        extend.feature,
        extend.flow,
    )


def test_small_photoflow_keeps_its_own_flow_stage_in_pose_and_refining():
    small, photo = SMALL_RECIPE, SMALL_PHOTOFLOW_RECIPE
    assert photo.flow.optim.steps == 5 * small.flow.optim.steps
    assert replace(photo.flow, optim=small.flow.optim) == small.flow
    assert photo.pose.optim.steps == small.pose.optim.steps // 2
    for stage in ("pose", "refine"):
        config = getattr(photo, stage)
        assert config.photo_flow is not None and config.photo_flow.stage == photo.flow
    plain_pose = replace(photo.pose, photo_flow=None, optim=small.pose.optim)
    assert plain_pose == small.pose
    assert replace(photo.refine, photo_flow=None) == small.refine
    assert (photo.network, photo.feature) == (small.network, small.feature)


def test_the_photo_flow_term_needs_a_flow_stage_and_a_positive_weight():
    with pytest.raises(ValueError, match="flow sub-stage"):
        PhotoFlowConfig(stage=SMALL_RECIPE.feature)
    with pytest.raises(ValueError, match="positive"):
        PhotoFlowConfig(stage=SMALL_RECIPE.flow, weight=0.0)
