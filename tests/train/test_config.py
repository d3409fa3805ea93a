from dataclasses import replace

from salientvo.train.config import RECIPES, SMALL_EXTEND_RECIPE, SMALL_RECIPE


def test_recipes_are_keyed_by_their_names():
    assert set(RECIPES) == {"paper", "small", "small-extend", "micro"}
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
