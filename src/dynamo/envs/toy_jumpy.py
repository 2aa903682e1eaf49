"""The toy world with the 'jumpy' distractor (see dynamo.envs.toy): registered as env 'toy_jumpy'."""

from functools import partial

from dynamo.envs import toy
from dynamo.envs.toy import (  # noqa: F401
    STATE_NAMES, TERMINAL_ACTION, aggregate_metrics, episode_metrics, make_expert)

DISTRACTOR = "jumpy"
make_env = partial(toy.make_env, distractor=DISTRACTOR)
expert_episode = partial(toy.expert_episode, distractor=DISTRACTOR)
