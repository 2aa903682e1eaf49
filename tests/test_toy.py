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


@pytest.mark.parametrize("fixed_base", [True, False])
def test_expert_solves_the_fixed_target_world(fixed_base):
    from dynamo.envs import toy_fixed

    eps = [toy_fixed.expert_episode(seed, 32, fixed_base=fixed_base) for seed in range(20)]
    assert np.mean([e["success"] for e in eps]) >= 0.9
    e = eps[0]
    T = len(e["action"])
    assert e["frames"].shape == (T, 1, 32, 32, 3) and e["state"].shape == (T, 8)
    assert np.abs(e["action"]).max() <= toy.MAX_STEP + 1e-6


def test_fixed_world_target_and_arm_base_are_fixed_the_block_is_not():
    from dynamo.envs import base, toy_fixed

    env = base.make_env("toy_fixed", image_size=16)
    states = np.array([env.reset(seed=s)[0]["state"] for s in range(50)])
    assert np.allclose(states[:, 4:6], toy_fixed.TARGET)                    # the target never moves
    assert np.allclose(env.pivot, toy_fixed.PIVOT)
    block, agent = states[:, 2:4], states[:, 0:2]
    assert np.all((block >= toy_fixed.BLOCK_LO) & (block <= toy_fixed.BLOCK_HI))
    assert np.all((agent >= toy_fixed.AGENT_LO) & (agent <= toy_fixed.AGENT_HI))
    assert np.ptp(block[:, 0]) > 0.3                                          # wide enough that a blind policy misses
    # the arm is the agent's link from a fixed base: the same agent position gives the same arm
    env.reset(seed=1)
    a = env.state()[6:8]
    env.reset(seed=2)
    env.agent = np.array(states[1, 0:2], dtype=np.float64)
    assert np.allclose(env.state()[6:8], a, atol=1e-6)


def test_fixed_world_off_centre_push_carries_the_block():
    """Within the friction cone the block moves with the pusher; in toy_robot the same push slides it sideways."""
    from dynamo.envs import toy_fixed

    moved = {}
    envs = {"fixed": toy_fixed.ToyFixedEnv(image_size=16), "robot": toy.ToyPushEnv(16, distractor="robot")}
    for name, env in envs.items():
        env.reset(seed=0)
        env.block = np.array([0.5, 0.55])
        env.agent = env.block + np.array([0.03, toy.R_AGENT + toy.R_BLOCK])   # below the block, 0.03 off centre
        start = env.block.copy()
        for _ in range(5):
            env.step(np.array([0.0, -toy.MAX_STEP]))                          # straight up
        moved[name] = env.block - start
    assert abs(moved["fixed"][0]) < 0.005 and moved["fixed"][1] < -0.1         # (almost) straight up with the agent
    assert abs(moved["robot"][0]) > 4 * abs(moved["fixed"][0])                 # slid off sideways


def test_fixed_arm_world_moves_the_arm_base_not_the_target():
    from dynamo.envs import base, toy_fixed

    env = base.make_env("toy_fixed_arm", image_size=16)
    pivots, targets = [], []
    for s in range(30):
        obs, _ = env.reset(seed=s)
        pivots.append(env.pivot.copy())
        targets.append(obs["state"][4:6])
    pivots = np.array(pivots)
    assert np.allclose(targets, toy_fixed.TARGET)
    assert len(set(pivots[:, 1].round(3))) == 2 and np.ptp(pivots[:, 0]) > 0.2   # top or bottom edge, anywhere along it


def test_one_episode_loop_pairs_observations_with_actions_and_keeps_the_terminal_frame_as_declared():
    """dynamo.envs.episode.run_episode: frame/state t is what action t saw, infos are the step infos only, and the
    terminal observation is kept (with the last or a zero action) only when the env terminated the episode."""
    from dynamo.envs.episode import run_episode
    from dynamo.envs.experts.toy_expert import ToyExpert

    env = toy.ToyPushEnv(image_size=16)
    runs = {rule: run_episode(env, ToyExpert(env, seed=1), 0, env.max_steps, terminal_action=rule)
            for rule in (None, "hold", "zero")}
    plain = runs[None]
    T = len(plain["infos"])
    assert plain["terminated"] and not plain["truncated"] and T < env.max_steps
    assert plain["frames"].shape == (T, 1, 16, 16, 3) and plain["state"].shape == (T, 8) and plain["action"].shape == (T, 2)
    assert np.array_equal(plain["state"][0], env.reset(seed=0)[0]["state"])          # the reset observation comes first
    assert np.array_equal(plain["final_obs"]["state"], runs["hold"]["state"][-1])   # the kept frame is the last obs
    for rule, last in (("hold", plain["action"][-1]), ("zero", np.zeros(2, np.float32))):
        ep = runs[rule]
        assert len(ep["action"]) == len(ep["frames"]) == len(ep["state"]) == T + 1 and len(ep["infos"]) == T
        assert np.array_equal(ep["action"][:T], plain["action"]) and np.array_equal(ep["action"][-1], last)
    # cut short by max_steps (or truncated by the env): no terminal frame, whatever the rule
    cut = run_episode(env, ToyExpert(env, seed=1), 0, 5, terminal_action="hold")
    assert len(cut["action"]) == len(cut["infos"]) == 5 and not cut["terminated"]
    assert run_episode(env, ToyExpert(env, seed=1), 0, 5, record=False)["frames"] is None
    with pytest.raises(ValueError, match="terminal_action"):
        run_episode(env, ToyExpert(env, seed=1), 0, 5, terminal_action="stay")


def test_toy_demonstrations_and_evaluation_count_the_same_steps():
    """The toy's metrics count env steps (the step infos): an expert_episode's ``steps`` is its number of actions
    (no terminal frame), and evaluation reports the same count (it used to report one step fewer)."""
    from dynamo.eval.rollout import RandomPolicy, evaluate

    e = toy.expert_episode(0, 16)
    assert e["metrics"]["steps"] == len(e["action"]) and toy.TERMINAL_ACTION is None
    r = evaluate("toy", RandomPolicy, 2, image_size=16, max_steps=7, progress=False)
    assert [ep["steps"] for ep in r["episodes"]] == [7, 7] and r["summary"]["steps"] == 14
