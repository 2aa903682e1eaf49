"""Push-T env wrapper, state set/get, metrics and the scripted expert's demonstrations."""

import numpy as np
import pytest

pytest.importorskip("gym_pusht")

from dynamo import DynamoError  # noqa: E402
from dynamo.envs import base  # noqa: E402
from dynamo.envs import pusht  # noqa: E402


def test_observation_spaces_and_coverage():
    env = base.make_env("pusht", image_size=32, seed=7)
    obs, info = env.reset()
    assert obs["pixels"].shape == (1, 32, 32, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (5,) and obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (2,) and float(env.action_space.high[0]) == 512.0
    assert 0.0 <= info["coverage"] <= 1.0
    # the render is gym-pusht's own (pygame drawing + cv2 resize), pixel for pixel
    assert np.array_equal(obs["pixels"][0], env.sim._render())
    obs2, reward, terminated, truncated, info = env.step(obs["state"][:2] + 20.0)
    assert info["coverage"] == pytest.approx(env.sim._get_coverage())
    assert not truncated and isinstance(terminated, bool)
    # same seed, same start
    obs3, _ = env.reset(seed=7)
    assert np.array_equal(obs3["state"], obs["state"])


def test_step_limit_truncates():
    env = pusht.make_env(image_size=16, max_steps=5, render=False)
    obs, _ = env.reset(seed=1)
    assert "pixels" not in obs
    flags = [env.step(np.array([256.0, 256.0]))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]
    assert pusht.make_env().max_steps == 300


def test_set_state_is_exact_and_coverage_recomputes():
    env = pusht.make_env(image_size=16)
    env.reset(seed=3)
    for a in ([100, 100], [300, 250], [260, 260]):
        env.step(np.array(a, float))
    s = env.state()
    fresh = pusht.make_env(image_size=16)
    fresh.reset(seed=99)
    fresh.set_state(s)
    assert np.allclose(fresh.state(), s, atol=1e-4)           # angle before position: no drift
    assert pusht.state_coverage(s) == pytest.approx(env.coverage(), abs=1e-5)
    # gym-pusht's legacy reset_to_state sets position before angle and moves the block
    legacy = pusht.make_env(image_size=16)
    legacy.reset(options={"reset_to_state": s.astype(np.float64)})
    assert np.abs(legacy.state()[2:4] - s[2:4]).max() > 1e-3


def test_metrics():
    infos = [{"coverage": c} for c in (0.1, 0.97, 0.5)]
    m = pusht.episode_metrics(infos)
    assert m == {"final_coverage": 0.5, "max_coverage": 0.97, "success": False}
    assert pusht.episode_metrics([{"coverage": 0.951}])["success"]
    agg = pusht.aggregate_metrics([m, pusht.episode_metrics([{"coverage": 0.96}])])
    assert agg["episodes"] == 2 and agg["success_rate"] == 0.5
    assert agg["final_coverage_mean"] == pytest.approx(0.73) and agg["max_coverage_mean"] == pytest.approx(0.965)


def test_bad_image_size():
    with pytest.raises(DynamoError):
        pusht.make_env(image_size=0)


def test_expert_episode_pairs_observations_with_actions():
    seed = 3
    ep = pusht.expert_episode(seed, image_size=24)
    T = len(ep["frames"])
    assert ep["success"] and ep["metrics"]["final_coverage"] > 0.95
    assert ep["frames"].shape == (T, 1, 24, 24, 3) and ep["frames"].dtype == np.uint8
    assert ep["state"].shape == (T, 5) and ep["action"].shape == (T, 2) and ep["action"].dtype == np.float32
    assert T == ep["metrics"]["steps"] + 1                      # + the final (success) observation
    assert np.array_equal(ep["action"][-1], ep["action"][-2])   # paired with a hold action
    # frame/state 0 is the reset observation the first action was chosen from
    env = pusht.make_env(image_size=24)
    obs, _ = env.reset(seed=seed)
    assert np.array_equal(obs["pixels"], ep["frames"][0]) and np.array_equal(obs["state"], ep["state"][0])
    # replaying the actions in the real env reproduces the stored observations (obs_t, a_t pairs)
    for t in range(T - 1):
        assert np.allclose(obs["state"], ep["state"][t], atol=1e-3), t
        obs, *_ = env.step(ep["action"][t])
    assert np.allclose(obs["state"], ep["state"][-1], atol=1e-3)
    assert pusht.state_coverage(ep["state"][-1]) > pusht.SUCCESS_COVERAGE
    assert np.all((ep["action"] >= 0) & (ep["action"] <= 512))


def test_expert_is_deterministic_per_seed():
    a = pusht.expert_episode(2, image_size=16)
    b = pusht.expert_episode(2, image_size=16)
    assert np.array_equal(a["action"], b["action"]) and np.array_equal(a["frames"], b["frames"])
