"""Block Pushing on pybullet: env contract, reset distribution, action semantics, oracle demonstrations
written to a two-view store whose final states are successes, and the paper's metric."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from dynamo.envs import base as envs  # noqa: E402
from dynamo.envs import blockpush as bp  # noqa: E402
from dynamo.envs.experts.blockpush_expert import MODES, mode_for_seed  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = bp.make_env(image_size=32)
    yield e
    e.close()


def test_reset_contract_and_distribution(env):
    obs, info = env.reset(seed=3)
    assert obs["pixels"].shape == (2, 32, 32, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (bp.STATE_DIM,) and obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert info["blocks_in_target"] == 0
    # the two cameras see different images, and both see something (not a blank frame)
    assert not np.array_equal(obs["pixels"][0], obs["pixels"][1])
    assert all(obs["pixels"][v].std() > 5 for v in range(2))
    s = obs["state"]
    np.testing.assert_allclose(s[:2], bp.EFFECTOR_START, atol=0.005)
    blocks, targets = s[2:8].reshape(2, 3), s[8:12].reshape(2, 2)
    assert np.linalg.norm(blocks[0, :2] - blocks[1, :2]) > 0.1
    assert np.all(np.abs(blocks[:, 0] - 0.4) <= 0.1 + 1e-3) and np.all(np.abs(blocks[:, 1] + 0.2) <= 0.15 + 1e-3)
    assert np.all((0 <= blocks[:, 2]) & (blocks[:, 2] < np.pi / 2))
    np.testing.assert_allclose(sorted(np.abs(targets[:, 0] - 0.4)), [0.12, 0.12], atol=0.006)
    np.testing.assert_allclose(targets[:, 1], 0.2, atol=0.008)
    # seeded resets are reproducible, different seeds differ
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(again["state"], s)
    other, _ = env.reset(seed=4)
    assert not np.allclose(other["state"][2:8], s[2:8])


def test_actions_are_clipped_deltas_at_fixed_height(env):
    env.reset(seed=0)
    start = env.effector_target.copy()
    _, _, term, trunc, info = env.step([1.0, -1.0])  # far beyond the bound: clipped to max_delta
    np.testing.assert_allclose(env.effector_target - start, [env.cfg.max_delta, -env.cfg.max_delta])
    for _ in range(4):
        env.step([0.0, 0.0])
    np.testing.assert_allclose(env.effector_xy(), env.effector_target, atol=0.003)  # IK tracks the target
    z = env.sim.getBasePositionAndOrientation(env.pusher)[0][2]
    assert abs(z - (bp.PUSHER_TIP_Z + bp.PUSHER_LENGTH / 2)) < 0.003
    for _ in range(30):                     # the target stays inside the workspace
        env.step([0.0, -0.03])
    assert env.effector_target[1] == pytest.approx(bp.WORKSPACE[0, 1])
    assert not term and not trunc and "blocks_in_target" in info


def test_blocks_in_target_counts_distinct_targets_within_tolerance():
    t = np.array([[0.3, 0.2], [0.5, 0.2]])
    assert bp.blocks_in_target(np.array([[0.3, 0.2], [0.5, 0.2]]), t, 0.05) == 2
    assert bp.blocks_in_target(np.array([[0.5, 0.21], [0.3, 0.19]]), t, 0.05) == 2   # opposite colours count
    assert bp.blocks_in_target(np.array([[0.3, 0.2], [0.31, 0.21]]), t, 0.05) == 1   # one target, two blocks
    assert bp.blocks_in_target(np.array([[0.3, 0.249], [0.4, 0.0]]), t, 0.05) == 1
    assert bp.blocks_in_target(np.array([[0.3, 0.251], [0.4, 0.0]]), t, 0.05) == 0


def test_modes_balanced_and_oracle_plans_follow_them(env):
    modes = [mode_for_seed(s) for s in range(40)]
    assert {m: modes.count(m) for m in MODES} == {m: 10 for m in MODES}
    ex = bp.make_expert(env)
    env.reset(seed=6)
    ex.reset()                                # default: the mode of the env's reset seed
    assert ex.mode == mode_for_seed(6) == ("green", "same")
    assert ex.plan == [(1, 1), (0, 0)]
    ex.reset(mode=("red", "opposite"))
    assert ex.plan == [(0, 1), (1, 0)]
    with pytest.raises(Exception, match="unknown mode"):
        ex.reset(mode=("blue", "same"))


def test_metrics():
    infos = [{"blocks_in_target": 0}, {"blocks_in_target": 1}, {"blocks_in_target": 2}]
    m = bp.episode_metrics(infos)
    assert m == {"blocks_in_target": 2, "max_blocks_in_target": 2, "success": True}
    per = [m, bp.episode_metrics(infos[:2]), bp.episode_metrics(infos[:1])]
    agg = envs.aggregate_metrics("blockpush", per)
    assert agg == {"blocks_in_target_mean": 1.0, "p1": pytest.approx(2 / 3), "p2": pytest.approx(1 / 3), "episodes": 3}


def test_oracle_episodes_to_two_view_store(tmp_path):
    from dynamo.data.store import EpisodeStore
    from dynamo.data.writer import write_store

    seeds = [0, 1, 2, 3]                      # one of each mode
    eps = [bp.expert_episode(s, image_size=32) for s in seeds]
    assert sorted(e["mode"] for e in eps) == sorted("-".join(m) for m in MODES)
    for s, e in zip(seeds, eps):
        T = len(e["action"])
        assert e["success"] and e["metrics"]["seed"] == s and e["metrics"]["blocks_in_target"] == 2
        assert e["frames"].shape == (T, 2, 32, 32, 3) and e["frames"].dtype == np.uint8
        assert e["state"].shape == (T, bp.STATE_DIM) and e["action"].shape == (T, 2)
        assert T <= 351 and np.abs(e["action"]).max() <= 0.03 + 1e-6
        assert np.array_equal(e["action"][-1], [0, 0])    # the success frame is held
    store = write_store(tmp_path / "bp", ({k: e[k] for k in ("frames", "state", "action")} for e in eps),
                        attrs={"env": "blockpush", "image_size": 32})
    store = EpisodeStore(store.path)
    assert store.n_episodes == 4 and store.n_views == 2 and store.image_shape == (32, 32)
    assert store.views == ["img", "img_1"]
    state, ends = store.array("state"), store.episode_ends
    for e, end in enumerate(ends):
        final = state[end - 1]
        blocks, targets = final[2:8].reshape(2, 3)[:, :2], final[8:12].reshape(2, 2)
        assert bp.blocks_in_target(blocks, targets, 0.05) == 2          # stored final state is a success
        first = state[store.episode_starts[e]]
        assert bp.blocks_in_target(first[2:8].reshape(2, 3)[:, :2], first[8:12].reshape(2, 2), 0.05) == 0
    ep0 = store.episode(0)
    np.testing.assert_array_equal(ep0["frames"], eps[0]["frames"])
    assert not np.array_equal(ep0["frames"][0], ep0["frames"][-1])        # the scene changed
    # same seed, same demonstration
    again = bp.expert_episode(0, image_size=32)
    np.testing.assert_array_equal(again["action"], eps[0]["action"])


def test_dynamo_collect_blockpush(tmp_path):
    from dynamo.envs.collect import collect

    store = collect("blockpush", episodes=2, image_size=32, out=tmp_path / "c", progress=False)
    assert store.n_episodes == 2 and store.n_views == 2 and store.attrs["env"] == "blockpush"
    state = store.array("state")
    for end in store.episode_ends:
        final = state[end - 1]
        assert bp.blocks_in_target(final[2:8].reshape(2, 3)[:, :2], final[8:12].reshape(2, 2), 0.05) == 2
    assert store.frames(0, 3).shape == (3, 2, 32, 32, 3)


def test_collect_state_only_gives_the_same_demos_without_pixels(tmp_path, capsys):
    """--state-only simulates without the renderer: the same seeds give the same states and actions as a collection
    with pixels; the frames are zeros and anything that encodes images refuses the store in one line."""
    from dynamo import DynamoError
    from dynamo.cli import main
    from dynamo.data.store import EpisodeStore
    from dynamo.envs.collect import collect

    px = collect("blockpush", episodes=2, image_size=32, out=tmp_path / "px", progress=False)
    st = collect("blockpush", episodes=2, image_size=32, out=tmp_path / "st", progress=False, state_only=True)
    assert px.has_pixels and not st.has_pixels and st.attrs["pixels"] == "none"
    np.testing.assert_array_equal(st.episode_ends, px.episode_ends)
    np.testing.assert_array_equal(st.array("state"), px.array("state"))
    np.testing.assert_array_equal(st.array("action"), px.array("action"))
    assert px.frames(0, 5).any() and not st.episode(0)["frames"].any()      # replay (state policies) sees zeros
    with pytest.raises(DynamoError, match="--state-only"):
        st.frames(0, 1)
    # the same command with pixels is another dataset: refused, not "already complete"
    with pytest.raises(DynamoError, match="different dataset.*pixels"):
        collect("blockpush", episodes=2, image_size=32, out=tmp_path / "st", progress=False)
    capsys.readouterr()
    assert main(["collect", "pusht", "--episodes", "1", "--state-only", "--out", str(tmp_path / "p")]) == 2
    assert main(["pretrain", "--data", str(tmp_path / "st"), "--preset", "toy", "--steps", "1",
                 "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    assert main(["train-policy", "--data", str(tmp_path / "st"), "--encoder", "random", "--policy", "knn",
                 "--out", str(tmp_path / "pol_px"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "not simulated without pixels" in err[0]
    assert all("--state-only, so it has no pixels" in line for line in err[1:])
    assert not (tmp_path / "p").exists() and not (tmp_path / "pol_px" / "policy.json").exists()
    # a policy on the state trains on it
    assert main(["train-policy", "--data", str(tmp_path / "st"), "--encoder", "state", "--policy", "knn",
                 "--out", str(tmp_path / "pol"), "--no-progress"]) == 0
    assert EpisodeStore(tmp_path / "st").n_episodes == 2
