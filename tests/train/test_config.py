from dataclasses import replace

from salientvo.train.config import (
    RECIPES,
    SMALL_EXTEND_RECIPE,
    SMALL_PRIOR_RECIPE,
    SMALL_RECIPE,
)


def test_recipes_are_keyed_by_their_names():
    assert set(RECIPES) == {"paper", "small", "small-extend", "small-prior", "micro"}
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
