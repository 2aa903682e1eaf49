"""LIBERO Goal: the env contract, LIBERO's own success predicates, the scripted expert, two upright views, the store's
goal per episode, collection resume, and a goal-conditioned policy evaluated per goal (tiny sizes)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("libero")

from dynamo.envs import collect as C  # noqa: E402
from dynamo.envs import libero_goal as L  # noqa: E402
from dynamo.envs.episode import run_episode  # noqa: E402
from dynamo.errors import DynamoError  # noqa: E402

SIZE = 32


@pytest.fixture(scope="module")
def env():
    e = L.make_env(image_size=SIZE, render=False)
    yield e
    e.close()


def test_goals_have_names_and_instructions():
    assert len(L.GOALS) == 10 and L.goal_index("turn_on_the_stove") == 7 and L.goal_index(8) == 8
    assert L.instruction(8) == "Put the bowl on the plate"
    assert L.instruction("open_the_middle_drawer_of_the_cabinet") == "Open the middle layer of the drawer"
    assert len(set(L.TASK_INSTRUCTIONS)) == 10
    for bad in (10, -1, "make_tea", 2.0, True):
        with pytest.raises(DynamoError, match="unknown goal"):
            L.goal_index(bad)


def test_observation_and_seeded_reset(env):
    obs, info = env.reset(seed=13)
    assert info == {"goal": 3, "success": False} and env.goal == 3          # goal = seed % 10
    assert obs["pixels"].shape == (2, SIZE, SIZE, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (48,) and obs["state"].dtype == np.float32 and len(L.STATE_NAMES) == 48
    first = obs["state"].copy()
    rng_before = np.random.get_state()[1].copy()
    again, _ = env.reset(seed=13)
    assert np.array_equal(again["state"], first)                            # deterministic from the seed
    assert np.array_equal(np.random.get_state()[1], rng_before)             # the caller's np.random is left alone
    other, _ = env.reset(seed=14)
    bowl = slice(16, 19)
    assert 1e-4 < np.abs(other["state"][bowl] - first[bowl]).max() < 0.05  # seeded placements move objects by cm
    _, info = env.reset(seed=13, options={"goal": "turn_on_the_stove"})
    assert info["goal"] == 7


def test_success_is_the_goals_predicate_and_random_actions_reach_none(env):
    env.reset(seed=0)
    assert not any(env.goal_reached(g) for g in range(10))
    space = env.action_space
    space.seed(0)
    for _ in range(40):
        _, _, terminated, _, info = env.step(space.sample())
        assert not terminated and not info["success"]
    # open the middle drawer by hand: goal 0 (and no other) now holds
    adr = env.sim.model.get_joint_qpos_addr("wooden_cabinet_1_middle_level")
    lo, hi = env.sim.model.jnt_range[env.sim.model.joint_name2id("wooden_cabinet_1_middle_level")]
    env.sim.data.qpos[adr] = lo if abs(lo) > abs(hi) else hi
    env.sim.forward()
    assert env.goal_reached(0) and not env.goal_reached(7) and not env.goal_reached(8)


def test_metrics_per_goal():
    eps = [{"success": True, "goal": 0}, {"success": False, "goal": 0}, {"success": True, "goal": 7}]
    m = L.aggregate_metrics(eps)
    assert m["success_rate"] == pytest.approx(2 / 3) and m["episodes"] == 3
    assert m["success_per_goal"] == {L.GOALS[0]: 0.5, L.GOALS[7]: 1.0}
    assert L.episode_metrics([{"goal": 4, "success": False}, {"goal": 4, "success": True}]) == {"success": True, "goal": 4}


@pytest.mark.parametrize("goal", [0, 7, 8, 9])
def test_expert_solves_its_goal(env, goal):
    env.fixed_goal = goal
    try:
        ep = run_episode(env, L.make_expert(env), 10**9 + 77 * goal, L.MAX_STEPS, record=False)
    finally:
        env.fixed_goal = None
    assert ep["terminated"] and ep["infos"][-1]["success"] and ep["infos"][-1]["goal"] == goal


def test_views_come_out_the_right_way_up():
    """Our agentview frame equals robosuite's own camera image turned the right way up (its images are upside down)."""
    import os

    from libero.libero.envs import OffScreenRenderEnv

    ref = OffScreenRenderEnv(bddl_file_name=L.bddl_path(L.SCENE_BDDL), camera_heights=SIZE, camera_widths=SIZE,
                             hard_reset=False)
    try:
        np.random.seed(5)
        raw = ref.reset()
        ours = L.make_env(image_size=SIZE, decimate=None)
        try:
            ours.control.env.sim.set_state_from_flattened(ref.env.sim.get_state().flatten())
            ours.control.env.sim.forward()
            ours.renderer().sync(ours.sim)
            frames = ours.render_qpos(ours.qpos()).astype(np.float32)
        finally:
            ours.close()
    finally:
        ref.close()
    for v, cam in enumerate(L.CAMERAS):
        theirs = raw[f"{cam}_image"].astype(np.float32)
        upright, flipped = np.abs(frames[v] - theirs[::-1]).mean(), np.abs(frames[v] - theirs).mean()
        assert upright < 0.5 * flipped, (cam, upright, flipped)
    assert os.environ.get("MUJOCO_GL") == "egl" or "MUJOCO_GL" in os.environ


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """Two demonstrations (goals 0 and 1), collected with a kill after the first and a rerun."""
    tmp = tmp_path_factory.mktemp("libero")
    out = tmp / "lg.zarr"

    def kill_after_first(n, ep):
        if n == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        C.collect("libero_goal", 2, image_size=SIZE, out=out, progress=False, on_episode=kill_after_first)
    partial = (tmp / "lg.zarr.partial").exists() and not out.exists()
    ran = []
    store = C.collect("libero_goal", 2, image_size=SIZE, out=out, progress=False, on_episode=lambda n, ep: ran.append(n))
    return store, partial, ran


def test_collect_stores_goals_both_views_and_resumes_after_a_kill(collected):
    store, partial, ran = collected
    assert partial and ran == [2]                               # killed: a partial; rerun: only the missing episode
    assert store.n_views == 2 and store.image_shape == (SIZE, SIZE)
    assert list(store.episode_tasks()) == [0, 1]                # seeds 0, 1 -> goals 0, 1
    assert store.attrs["task_names"][:2] == list(L.GOALS[:2]) and store.attrs["task_instructions"][1] == L.instruction(1)
    assert store.attrs["state_names"] == L.STATE_NAMES
    ep = store.episode(1)
    assert ep["frames"].shape[1:] == (2, SIZE, SIZE, 3) and ep["frames"].std() > 5      # rendered, not blank
    assert not np.array_equal(ep["frames"][0, 0], ep["frames"][0, 1])                 # two different cameras
    assert not np.array_equal(ep["frames"][0, 0], ep["frames"][-1, 0])                # the scene changed


def test_missing_extra_is_one_clear_line(tmp_path):
    code = ("import sys; sys.modules['libero'] = None\n"
            "from dynamo.envs.base import make_env\n"
            "from dynamo.errors import DynamoError\n"
            "try:\n    make_env('libero_goal')\nexcept DynamoError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "pip install 'dynamo[libero]'" in out.stdout and "libero_goal" in out.stdout, out.stdout + out.stderr


def test_goal_conditioned_policy_is_evaluated_per_goal(collected, tmp_path):
    """A goal-conditioned policy on the state: each evaluation episode gets the last observation of an expert demo
    of its own goal from an unseen seed, and the report gives success per goal."""
    from dynamo.eval.rollout import evaluate
    from dynamo.policies import train_policy
    from dynamo.policies.deploy import load_policy

    store = collected[0]
    out = tmp_path / "pol"
    train_policy(store.path, "state", "mlp", out, overrides={"goal_conditioned": True, "steps": 20, "batch_size": 16},
                 progress=False, tensorboard=False)
    seen = []

    def factory():
        p = load_policy(out)
        real = p.set_goal

        def set_goal(obs):
            seen.append(obs["state"].copy())
            real(obs)

        p.set_goal = set_goal
        return p

    r = evaluate("libero_goal", factory, 2, image_size=SIZE, max_steps=5, progress=False)
    eps = r["episodes"]
    assert [e["goal"] for e in eps] == [0, 1] and all(e["goal_seed"] - e["seed"] == L.GOAL_SEED_OFFSET for e in eps)
    assert len(seen) == 2 and abs(seen[0][45]) > 0.01 and abs(seen[1][45]) < 0.01   # goal 0's demo ends with the drawer open
    assert set(r["summary"]["success_per_goal"]) == {L.GOALS[0], L.GOALS[1]}
    with pytest.raises(DynamoError, match="goal-conditioned"):
        evaluate("toy", factory, 1, image_size=SIZE, progress=False)
