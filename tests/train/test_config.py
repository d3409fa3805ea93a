from dataclasses import replace

import pytest

from salientvo.train.config import ConfidenceTarget, PhotoFlowConfig, SubStage
from salientvo.train.recipes import MICRO_RECIPE, PAPER_RECIPE, RECIPES, SMALL_RECIPE


def test_recipes_are_the_maintained_ones_keyed_by_their_names():
    assert set(RECIPES) == {"paper", "small", "finetune", "micro"}
    assert all(recipe.name == name for name, recipe in RECIPES.items())


def test_small_and_micro_are_derived_from_paper_where_they_do_not_say_otherwise():
    # fields neither recipe sets keep the paper's values
    for recipe in (SMALL_RECIPE, MICRO_RECIPE):
        assert recipe.pose.loss_from_update == 0 != PAPER_RECIPE.pose.loss_from_update
        assert recipe.pose.max_scale == PAPER_RECIPE.pose.max_scale
        assert recipe.pose.ba == PAPER_RECIPE.pose.ba
        assert recipe.feature.temperature == PAPER_RECIPE.feature.temperature
    assert SMALL_RECIPE.pose.patch_lifetime == 8 < PAPER_RECIPE.pose.patch_lifetime == 13


def test_finetune_differs_from_small_in_its_schedule_start_and_loss_only():
    from salientvo.train.recipes import FINETUNE_RECIPE

    for stage in ("pose", "refine"):
        small, tuned = getattr(SMALL_RECIPE, stage), getattr(FINETUNE_RECIPE, stage)
        assert tuned.optim.lr <= small.optim.lr and tuned.loss.epipolar_weight > 0
        same = replace(
            tuned,
            optim=small.optim,
            loss=small.loss,
            head_grad_clip=None,
            frozen_encoders=(),
            start=None,
            validate_every=small.validate_every,
        )
        assert same == small
    assert FINETUNE_RECIPE.network == SMALL_RECIPE.network


def test_string_choices_become_enums_and_unknown_ones_are_refused():
    flow = replace(SMALL_RECIPE.flow, sub_stage="flow", confidence_target="landed")
    assert flow.sub_stage is SubStage.FLOW and flow.confidence_target is ConfidenceTarget.LANDED
    assert SMALL_RECIPE.feature.sub_stage is SubStage.FEATURE
    with pytest.raises(ValueError, match="sub_stage must be one of 'feature', 'flow'"):
        replace(SMALL_RECIPE.flow, sub_stage="pose")
    with pytest.raises(ValueError, match="confidence_target"):
        replace(SMALL_RECIPE.flow, confidence_target="mse")
    # the run's config.json holds the plain value
    assert '"sub_stage": "flow"' in SMALL_RECIPE.to_json()


def test_the_photo_flow_term_needs_a_flow_stage_and_a_positive_weight():
    with pytest.raises(ValueError, match="flow sub-stage"):
        PhotoFlowConfig(stage=SMALL_RECIPE.feature)
    with pytest.raises(ValueError, match="positive"):
        PhotoFlowConfig(stage=SMALL_RECIPE.flow, weight=0.0)
