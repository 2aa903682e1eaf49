"""Franka Kitchen on plain mujoco: env contract, seeded resets, D4RL completion rule, the paper's metric, the
scripted expert completing its 4 planned tasks, a random policy completing none, and each episode's task order
(in a collected store; handed to a task-conditioned policy at evaluation)."""

import os

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium_robotics")
kt = pytest.importorskip("dynamo.envs.kitchen")
from dynamo.envs.episode import run_episode  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = kt.make_env(image_size=24)
    yield e
    e.close()


def test_mujoco_gl_is_set_before_mujoco_is_imported():
    assert os.environ.get("MUJOCO_GL")           # egl unless the user chose (setdefault in the module)


def test_observation_contract(env):
    obs, info = env.reset(seed=1)
    assert obs["pixels"].shape == (1, 24, 24, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (kt.STATE_DIM,) == (len(kt.STATE_NAMES),) == (30,)
    assert obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (9,) and env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    assert obs["pixels"].std() > 5                # a real frame, not a blank one
    assert info["completed"] == [] and info["tasks_completed"] == 0 and not info["is_success"]
    assert len(info["tasks"]) == 4 and len(set(info["tasks"])) == 4 and set(info["tasks"]) <= set(kt.TASKS)
    # the state is qpos: robot joints then objects (kettle position at its D4RL start)
    np.testing.assert_allclose(obs["state"][23:26], kt.INIT_QPOS[23:26], atol=1e-5)
    np.testing.assert_allclose(obs["state"][:7], kt.INIT_QPOS[:7], atol=env.init_noise + 1e-6)
    obs2, _, term, trunc, info2 = env.step(np.zeros(9, np.float32))
    assert obs2["pixels"].shape == (1, 24, 24, 3) and not term and not trunc
    assert set(info2) >= {"tasks", "completed", "tasks_completed", "new_completions", "is_success"}
    state_only = kt.make_env(image_size=24, render=False)
    o, _ = state_only.reset(seed=1)
    assert o["pixels"].shape == (1, 24, 24, 3) and not o["pixels"].any()
    np.testing.assert_array_equal(o["state"], obs["state"])


def test_reset_is_deterministic_from_the_seed(env):
    a, ia = env.reset(seed=5)
    b, ib = env.reset(seed=5)
    np.testing.assert_array_equal(a["state"], b["state"])
    np.testing.assert_array_equal(a["pixels"], b["pixels"])
    assert ia["tasks"] == ib["tasks"] == list(kt.tasks_for_seed(5))
    c, _ = env.reset(seed=6)
    assert not np.allclose(a["state"][:7], c["state"][:7])            # seeded arm-joint noise
    # the planned tasks vary by seed: 4 of the 7 in many orders
    plans = [kt.tasks_for_seed(s) for s in range(40)]
    assert len(set(plans)) > 30 and all(len(set(p)) == 4 for p in plans)
    assert {p[0] for p in plans} == set(kt.TASKS)
    # same seed, same actions -> same trajectory
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (5, 9)).astype(np.float32)
    runs = []
    for _ in range(2):
        env.reset(seed=9)
        runs.append(np.stack([env.step(x)[0]["state"] for x in acts]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_d4rl_completion_rule():
    q = kt.INIT_QPOS.copy()
    assert kt.tasks_done(q) == []
    assert kt.BONUS_THRESH == 0.3
    for task in kt.TASKS:
        g = q.copy()
        g[kt.OBS_ELEMENT_INDICES[task]] = kt.OBS_ELEMENT_GOALS[task]
        assert kt.tasks_done(g) == [task]
    near, far = q.copy(), q.copy()
    near[22], far[22] = -0.75 + 0.29, -0.75 + 0.31         # microwave door: distance 0.29 / 0.31 to the goal
    assert kt.tasks_done(near) == ["microwave"] and kt.tasks_done(far) == []


def test_completion_is_detected_by_the_env():
    env = kt.make_env(image_size=16, render=False)
    env.reset(seed=0)
    q = env.data.qpos.copy()
    q[kt.OBS_ELEMENT_INDICES["slide cabinet"]] = kt.OBS_ELEMENT_GOALS["slide cabinet"]
    q[kt.OBS_ELEMENT_INDICES["kettle"]] = kt.OBS_ELEMENT_GOALS["kettle"] + np.array([0, 0, 0.005, 0, 0, 0, 0])
    env.set_state(q)
    _, reward, term, _, info = env.step(np.zeros(9))
    assert sorted(info["new_completions"]) == ["kettle", "slide cabinet"]
    assert sorted(info["completed"]) == ["kettle", "slide cabinet"] and info["tasks_completed"] == 2
    assert reward == 2.0 and not term
    _, _, _, _, info = env.step(np.zeros(9))
    assert info["new_completions"] == [] and info["tasks_completed"] == 2     # counted once, then kept
    for task in ("microwave", "hinge cabinet"):                             # 4 tasks completed: episode ends
        q = env.data.qpos.copy()
        q[kt.OBS_ELEMENT_INDICES[task]] = kt.OBS_ELEMENT_GOALS[task]
        env.set_state(q)
    _, _, term, trunc, info = env.step(np.zeros(9))
    assert term and not trunc and info["tasks_completed"] == 4
    _, info = env.reset(seed=0)                                             # a fresh reset flags nothing
    assert info["completed"] == [] and kt.tasks_done(env.data.qpos) == []
    _, _, _, _, info = env.step(np.zeros(9))
    assert info["completed"] == []


def test_metrics_count_any_of_the_seven_tasks_capped_at_four():
    def info(done, planned=("microwave", "kettle", "light switch", "slide cabinet")):
        return {"completed": list(done), "tasks": list(planned),
                "episode_tasks_completed": sum(t in done for t in planned),
                "is_success": all(t in done for t in planned)}
    all4 = ["microwave", "kettle", "light switch", "slide cabinet"]
    five = [*all4, "hinge cabinet"]
    other = ["bottom burner", "top burner", "hinge cabinet"]
    eps = [kt.episode_metrics([info([]), info(all4)]), kt.episode_metrics([info(five)]),
           kt.episode_metrics([info(other)]), kt.episode_metrics([])]
    assert [e["tasks_completed"] for e in eps] == [4, 4, 3, 0]
    assert [e["success"] for e in eps] == [True, True, False, False]
    agg = kt.aggregate_metrics(eps)
    assert agg["tasks_completed_mean"] == pytest.approx(2.75) and agg["episodes"] == 4
    assert agg["tasks_completed_hist"] == [0.25, 0.0, 0.0, 0.25, 0.5] and "p1" not in agg
    assert agg["success_rate"] == 0.5


def test_random_policy_completes_nothing():
    from dynamo.eval.rollout import RandomPolicy

    env = kt.make_env(image_size=16, render=False, max_steps=150)
    policy = RandomPolicy()
    policy.bind_env(env)
    for seed in (0, 1):
        ep = run_episode(env, policy, seed, env.max_steps, record=False)   # seeds the action space with the seed
        assert len(ep["infos"]) == 150 and kt.episode_metrics(ep["infos"])["tasks_completed"] == 0


@pytest.mark.parametrize("seed", [0, 7])     # together these plan all 7 tasks
def test_expert_completes_its_four_tasks(seed):
    env = kt.make_env(image_size=16, render=False)
    expert = kt.make_expert(env)
    ep = run_episode(env, expert, seed, env.max_steps, record=False, terminal_action=kt.TERMINAL_ACTION)
    m = kt.episode_metrics(ep["infos"])
    assert ep["terminated"] and len(ep["infos"]) <= kt.MAX_STEPS
    assert m["success"] and m["tasks_completed"] == 4
    assert sorted(m["completed"]) == sorted(kt.tasks_for_seed(seed))     # the planned ones, no others
    done = kt.tasks_done(env.data.qpos.astype(np.float64))              # the real signal, at the end
    assert set(done) == set(kt.tasks_for_seed(seed))


def test_expert_episode_shapes_and_convention():
    ep = kt.expert_episode(seed=3, image_size=16)
    T = ep["state"].shape[0]
    assert ep["frames"].shape == (T, 1, 16, 16, 3) and ep["frames"].dtype == np.uint8
    assert ep["state"].shape == (T, 30) and ep["state"].dtype == np.float32
    assert ep["action"].shape == (T, 9) and ep["action"].dtype == np.float32
    assert ep["success"] and ep["metrics"]["tasks_completed"] == 4
    assert ep["metrics"]["tasks"] == list(kt.tasks_for_seed(3)) and T == ep["metrics"]["steps"] + 1
    assert np.abs(ep["action"]).max() <= 1.0 and not ep["action"][-1].any()   # terminal frame + zero action
    # frame/state 0 is the reset observation, and replaying the actions reproduces the stored states
    env = kt.make_env(image_size=16)
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs["state"], ep["state"][0])
    np.testing.assert_array_equal(obs["pixels"], ep["frames"][0])
    for t in range(20):
        obs, *_ = env.step(ep["action"][t])
    np.testing.assert_array_equal(obs["state"], ep["state"][20])
    final = kt.tasks_done(ep["state"][-1].astype(np.float64))        # the last task completed shows as done
    assert ep["metrics"]["completed"][-1] in final and set(final) <= set(ep["metrics"]["tasks"])
    env.close()


def test_unknown_task_and_bad_size_are_user_errors():
    from dynamo.errors import DynamoError

    with pytest.raises(DynamoError, match="image size"):
        kt.make_env(image_size=0)
    with pytest.raises(DynamoError, match="unknown task"):
        kt.make_env(tasks=("dishwasher",))


def test_rendering_then_an_optimiser_does_not_crash():
    """mesa's software GL and triton each load an LLVM: after a kitchen frame is rendered, the first optimiser torch
    builds (it imports triton) used to segfault the process (collect, then pretrain, in one run). A fresh process,
    so that nothing imported triton before."""
    import subprocess
    import sys

    code = ("from dynamo.envs import kitchen as K\n"
            "env = K.make_env(image_size=16); env.reset(seed=0)\n"
            "import torch\n"
            "torch.optim.AdamW([torch.nn.Parameter(torch.zeros(2))], lr=1e-3)\n"
            "print('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-500:]


# ---- tasks: a collected store's task table, task-conditioned evaluation --------------------------------------------
def test_collect_records_each_episodes_task_order(tmp_path, monkeypatch):
    """`collect kitchen`: each episode's task is its planned order (name 'a, b, c, d', instruction 'a, then b, ...'),
    indexed into the store's table of the orders it holds (first appearance; a repeat: tests/test_baku.py)."""
    from dynamo.data.store import EpisodeStore
    from dynamo.envs import collect as C
    from dynamo.policies.tasks import store_tasks

    make = kt.make_env
    monkeypatch.setattr(kt, "make_env", lambda **kw: make(**{**kw, "render": False}))    # the tasks need no pixels
    C.collect("kitchen", 2, image_size=16, seed=0, out=tmp_path / "k.zarr", progress=False)
    store = EpisodeStore(tmp_path / "k.zarr")
    orders = [kt.tasks_for_seed(int(s)) for s in store.root["meta"]["episode_seeds"][:]]
    assert orders == [kt.tasks_for_seed(0), kt.tasks_for_seed(1)] and orders[0] != orders[1]
    index, names, instructions = store_tasks(store)
    assert list(index) == [0, 1] and names == [", ".join(o) for o in orders]
    assert instructions == [", then ".join(o) for o in orders] and kt.task_order(instructions[1]) == orders[1]


def test_collect_orders_plans_every_demo_from_a_fixed_pool(tmp_path, capsys):
    """`collect kitchen --set orders=2`: every demo plans one of order_pool(2) (seeded: the same seeds give the
    same orders, unlike the default draw of 840), the store keeps env_options, a store of the default draw in the
    same folder is refused, and a bad setting is one line naming it."""
    from dynamo.cli import main
    from dynamo.data.store import EpisodeStore

    pool = kt.order_pool(2)
    assert len(set(pool)) == 2 and kt.order_pool(8)[:2] == pool and len(set(kt.order_pool(840))) == 840
    default = [kt.tasks_for_seed(s) for s in range(6)]
    pooled = [kt.tasks_for_seed(s, orders=2) for s in range(6)]
    assert set(pooled) == set(pool) and not set(default) <= set(pool)
    out = tmp_path / "k2"
    args = ["collect", "kitchen", "--episodes", "4", "--image-size", "16", "--state-only", "--no-progress"]
    assert main([*args, "--set", "orders=2", "--out", str(out)]) == 0
    store = EpisodeStore(out)
    seeds = [int(s) for s in store.root["meta"]["episode_seeds"][:]]
    assert store.attrs["env_options"] == {"orders": 2}
    assert [kt.task_order(n) for n in store.attrs["task_names"]] == list(dict.fromkeys(
        kt.tasks_for_seed(s, orders=2) for s in seeds))                   # the pool's orders, first appearance
    assert main([*args, "--set", "orders=2", "--out", str(out)]) == 0   # the same dataset: already complete
    capsys.readouterr()
    for extra, msg in [([], r"env_options=\{'orders': 2\}, not None"),
                       (["--set", "orders=0"], r"orders=0 is out of range; orders takes an integer in \[1, 840\]"),
                       (["--set", "order=3"], r"unknown kitchen collect setting order \(did you mean orders\?\)")]:
        assert main([*args, *extra, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1
        assert __import__("re").search(msg, err), err


def test_action_noise_perturbs_execution_not_the_recorded_action():
    """action_noise (collect --set action_noise=S): the env executes the command plus seeded noise, so the same
    commands drift from a noise-free env's, the same seed drifts the same way, and the expert's recorded actions
    are its clean commands (its closed loop corrects the drift: the demo shows recoveries)."""
    from dynamo.errors import DynamoError

    def states(noise, seed=3):
        env = kt.make_env(image_size=16, render=False, action_noise=noise)
        env.reset(seed=seed)
        out = [env.step(np.full(9, 0.3, np.float32))[0]["state"] for _ in range(5)]
        env.close()
        return np.stack(out)

    clean, noisy = states(0.0), states(0.1)
    assert np.abs(noisy[:, :7] - clean[:, :7]).max() > 1e-3 and np.array_equal(noisy, states(0.1))
    assert not np.array_equal(noisy, states(0.1, seed=4) - states(0.0, seed=4) + clean)
    runs = {}
    for noise in (0.0, 0.1):
        env = kt.make_env(image_size=16, render=False, action_noise=noise)
        expert, said = kt.make_expert(env), []
        logged = type("Logged", (), {"reset": lambda self: expert.reset(),
                                     "act": lambda self, obs: said.append(expert.act(obs)) or said[-1]})()
        runs[noise] = (run_episode(env, logged, 0, 60), said)
        env.close()
    (clean_run, _), (noisy_run, said) = runs[0.0], runs[0.1]
    assert np.array_equal(noisy_run["action"][: len(said)], np.stack(said).astype(np.float32))   # recorded: commands
    assert np.abs(noisy_run["state"][:, :7] - clean_run["state"][:, :7]).max() > 1e-3   # executed: perturbed
    with pytest.raises(DynamoError, match=r"action_noise=2\.0 is not a noise std in \[0, 1\]"):
        kt.make_env(image_size=16, render=False, action_noise=2.0)


def test_handover_removes_the_experts_still_steps_and_keeps_it_succeeding(tmp_path, capsys):
    """handover (collect --set handover=H): the expert's moves hand over to the next before they converge and its
    grasps close while the hand still moves, so its demos stand still (every arm joint moving < 0.005 rad in a
    step) less, and never as long, as the default's (handover 1); it still completes its 4 tasks; the store
    records it; out of range is one line."""
    from dynamo.cli import main
    from dynamo.data.store import EpisodeStore

    def demo(h, seed):
        env = kt.make_env(image_size=8, render=False, handover=h)
        ep = kt.expert_episode(seed, 8, env=env)
        env.close()
        still = np.abs(np.diff(ep["state"][:, :7], axis=0)).max(1) < 0.005
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, still.astype(int), 0])))[::2]   # lengths of the still runs
        return ep, still.mean(), int(runs.max(initial=0))

    for seed in (0, 1):
        base, still1, run1 = demo(1.0, seed)
        ho, still3, run3 = demo(3.0, seed)
        assert base["success"] and ho["success"], seed
        assert still3 < 0.7 * still1 and run3 < run1, (seed, still1, still3, run1, run3)
    out = tmp_path / "ho"
    args = ["collect", "kitchen", "--episodes", "1", "--image-size", "16", "--state-only", "--no-progress"]
    assert main([*args, "--set", "handover=3", "--out", str(out)]) == 0
    assert EpisodeStore(out).attrs["env_options"] == {"handover": 3.0}
    capsys.readouterr()
    assert main([*args, "--set", "handover=0.5", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and "handover=0.5" in err, err


def test_resuming_a_partial_collected_without_tasks_says_so(tmp_path, monkeypatch):
    """A kitchen partial of an older dynamo (episodes without tasks): resuming it is one line that says what it is."""
    from dynamo.envs import collect as C
    from dynamo.errors import DynamoError

    make, expert = kt.make_env, kt.expert_episode
    monkeypatch.setattr(kt, "make_env", lambda **kw: make(**{**kw, "render": False}))
    monkeypatch.setattr(kt, "expert_episode", lambda *a, **k: {key: v for key, v in expert(*a, **k).items()
                                                               if key not in ("task", "instruction")})

    def kill_after_first(n, ep):
        raise KeyboardInterrupt

    out = tmp_path / "k.zarr"
    with pytest.raises(KeyboardInterrupt):
        C.collect("kitchen", 2, image_size=16, out=out, progress=False, on_episode=kill_after_first)
    monkeypatch.setattr(kt, "expert_episode", expert)
    with pytest.raises(DynamoError, match=r"k\.zarr\.partial was collected without tasks by an older dynamo: remove "
                                          r"it or choose another --out$"):
        C.collect("kitchen", 2, image_size=16, out=out, progress=False)


class _Recorder:
    """A policy on the state (no encoder: the harness turns pixels off) recording, at each reset, the task it was
    given and the order the env planned; it acts as the scripted expert on its first task only, else stands still."""

    encoder = None
    task = None
    task_names = [kt.task_name(kt.tasks_for_seed(s)) for s in (0, 1, 2)]
    log: list = []

    def bind_env(self, env):
        self.env, self.expert = env, kt.make_expert(env)

    def reset(self):
        _Recorder.log.append((self.task, kt.task_name(self.env.tasks)))
        self.expert.reset()

    def act(self, obs):
        return self.expert.act(obs) if self.task == self.task_names[0] else np.zeros(9, np.float32)


class _OrderPolicy(_Recorder):
    """Task-conditioned (``model.task_conditioned`` and ``set_task``), as a loaded BAKU policy is."""

    model = type("Model", (), {"task_conditioned": True})()

    def set_task(self, task):
        self.task = task


def test_task_conditioned_eval_cycles_through_the_policys_orders():
    """Episode i is reset into the policy's task i % n (not its seed's order) and the policy is told that task; the
    summary reports each task's numbers beside the overall ones (the expert does task 0's first sub-task in 35
    steps, the others stand still)."""
    from dynamo.eval import rollout

    _Recorder.log = []
    r = rollout.evaluate("kitchen", _OrderPolicy, episodes=4, image_size=16, max_steps=60, progress=False)
    names = _OrderPolicy.task_names
    want = [names[i % 3] for i in range(4)]
    assert _Recorder.log == list(zip(want, want)) and [e["task"] for e in r["episodes"]] == want
    assert want != [kt.task_name(kt.tasks_for_seed(rollout.eval_seed(0, i))) for i in range(4)]
    first = kt.task_order(names[0])[0]
    assert [e["completed"] for e in r["episodes"]] == [[first], [], [], [first]]
    s = r["summary"]
    assert list(s["per_task"]) == names and [t["episodes"] for t in s["per_task"].values()] == [2, 1, 1]
    assert [t["tasks_completed_mean"] for t in s["per_task"].values()] == [1.0, 0.0, 0.0]
    assert all(t["success_rate"] == 0.0 for t in s["per_task"].values())
    assert s["tasks_completed_mean"] == 0.5 and s["episodes"] == 4


def test_eval_without_task_conditioning_keeps_the_seeds_order():
    from dynamo.eval import rollout

    _Recorder.log = []
    r = rollout.evaluate("kitchen", _Recorder, episodes=2, image_size=16, max_steps=3, progress=False)
    seeds_orders = [kt.task_name(kt.tasks_for_seed(rollout.eval_seed(0, i))) for i in range(2)]
    assert _Recorder.log == [(None, o) for o in seeds_orders]
    assert "per_task" not in r["summary"] and not any("task" in e for e in r["episodes"])
    assert kt.episode_task(kt.make_env(image_size=16, render=False), rollout.eval_seed(0, 1)) == seeds_orders[1]


class _NotKitchenPolicy(_OrderPolicy):
    task_names = [_OrderPolicy.task_names[0], "push_left"]

    def __init__(self, resets):
        self.resets = resets                   # a file each reset appends to: a worker process's resets too

    def bind_env(self, env):
        self.env = env

    def reset(self):
        with open(self.resets, "a") as f:
            f.write(f"{self.task}\n")


@pytest.mark.parametrize("workers", [1, 2])
def test_policy_tasks_that_are_not_kitchen_orders_are_one_line(workers, capsys, monkeypatch, tmp_path):
    """A task-conditioned policy trained on other tasks: `dynamo eval --env kitchen` names the task in one line
    (from a worker process too) before any episode runs."""
    import functools

    from dynamo.cli import main
    from dynamo.eval import rollout

    resets = tmp_path / "resets.txt"
    factory = functools.partial(_NotKitchenPolicy, str(resets))
    monkeypatch.setattr(rollout, "policy_factory", lambda spec, env, overrides=None: (factory, "stub", None, "kitchen"))
    rc = main(["eval", "--policy", "stub", "--env", "kitchen", "--episodes", "2", "--workers", str(workers),
               "--image-size", "16", "--max-steps", "3", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "'push_left' is not a kitchen task order" in err and "Traceback" not in err and not resets.exists()
