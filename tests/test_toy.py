"""The embedded toy world: the expert solves it; the distractor ignores the actions (except the robot variant)."""

import numpy as np
import pytest

from dynamo.envs import toy


@pytest.mark.parametrize("distractor", toy.DISTRACTORS)
def test_expert_solves_the_toy_world(distractor):
    eps = [toy.expert_episode(seed, 32, distractor) for seed in range(30)]
    assert np.mean([e["success"] for e in eps]) >= 0.9
    e = eps[0]
    T = len(e["action"])
    assert e["frames"].shape == (T, 1, 32, 32, 3) and e["frames"].dtype == np.uint8 and e["state"].shape == (T, 8)
    assert np.abs(e["action"]).max() <= toy.MAX_STEP + 1e-6


@pytest.mark.parametrize("distractor", toy.DISTRACTORS)
def test_arm_moves_independently_of_the_actions(distractor):
    arms = []
    for sign in (1.0, -1.0):
        env = toy.ToyPushEnv(image_size=16, distractor=distractor)
        env.reset(seed=5)
        traj = []
        for _ in range(15):
            obs, *_ = env.step(np.array([sign * toy.MAX_STEP, 0.0]))
            traj.append(obs["state"][6:8])
        arms.append(np.array(traj))
    same = np.allclose(arms[0], arms[1])
    assert same == (distractor != "robot")


def test_block_is_small_and_the_arm_is_large():
    env = toy.ToyPushEnv(image_size=64)
    env.reset(seed=2)
    img = env.render().astype(int)
    red = (img[..., 0] > 200) & (img[..., 1] < 80)
    grey = (np.abs(img - toy._COL_ARM).sum(-1) < 30)
    assert 5 <= red.sum() <= 30 and grey.sum() > 8 * red.sum()
