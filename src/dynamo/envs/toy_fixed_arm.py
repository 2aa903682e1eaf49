"""toy_fixed with the arm's base placed at random per episode, as in toy_robot (anywhere along the top or the bottom
edge): registered as env 'toy_fixed_arm'. The large arm then varies far more across episodes than in toy_fixed, and
a random-init encoder's features follow it (see dynamo.envs.toy_fixed)."""

from functools import partial

from dynamo.envs import toy_fixed
from dynamo.envs.toy_fixed import (  # noqa: F401
    STATE_NAMES, TERMINAL_ACTION, aggregate_metrics, episode_metrics, make_expert)

make_env = partial(toy_fixed.make_env, fixed_base=False)
expert_episode = partial(toy_fixed.expert_episode, fixed_base=False)
