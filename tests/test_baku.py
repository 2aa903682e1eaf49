"""BAKU: the multi-task, task-conditioned transformer policy; tasks in the store, its importers, deployment."""

import json

import numpy as np
import pytest
import torch

from dynamo.data.windows import PolicyWindows
from dynamo.errors import DynamoError
from dynamo.policies import fit, make_policy, make_policy_config

# a tiny trunk: every fit here is a few hundred CPU steps
TINY = dict(n_embd=32, n_head=2, n_layer=2, head_hidden=64, head_depth=1, dropout=0.0, obs_horizon=2, pred_horizon=4,
            batch_size=64, lr=3e-3, warmup_steps=10)
TASKS = ["push_left", "push_right"]
INSTRUCTIONS = ["push the block to the left", "push the block to the right"]


def sign_world(episodes=24, T=12, seed=0):
    """Observations from one distribution for every task; the action is +s[:2] for task 0 and -s[:2] for task 1."""
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(episodes * T, 4)).astype(np.float32)
    tasks = np.arange(episodes) % 2
    sign = np.where(np.repeat(tasks, T) == 0, 1.0, -1.0)[:, None]
    return S, (sign * S[:, :2]).astype(np.float32), np.arange(1, episodes + 1) * T, tasks


def sign_store(path, episodes=12, T=10, seed=0, tasks=True):
    from dynamo.data.writer import write_store

    S, A, ends, task = sign_world(episodes, T, seed)
    frames = np.zeros((T, 8, 8, 3), np.uint8)

    def gen():
        for e in range(episodes):
            sl = slice(e * T, (e + 1) * T)
            yield {"frames": frames, "state": S[sl], "action": A[sl],
                   "episode_meta": {"episode_tasks": np.int64(task[e])} if tasks else None}

    attrs = {"task_names": TASKS, "task_instructions": INSTRUCTIONS} if tasks else {}
    return write_store(path, gen(), attrs=attrs)


def held_out_error(pol, seed=1):
    S, A, ends, tasks = sign_world(8, 12, seed)
    w = PolicyWindows(S, A, ends, pol.config.obs_horizon, pol.config.pred_horizon, episode_tasks=tasks)
    b = w.batch(torch.arange(len(w)))
    pred = pol.act_chunk(b["obs"], None, b["task"] if pol.task_conditioned else None)[:, 0]     # (N, da)
    true = b["action"][:, -1, 0]
    return float(((pred - true) ** 2).mean()), float((torch.sign(pred) == torch.sign(true)).float().mean())


def test_task_decides_the_action_and_the_token_is_what_tells():
    """(a) Same observations, the task flips the action: BAKU solves it; without its task token it cannot."""
    S, A, ends, tasks = sign_world()
    errors = {}
    for cond in (True, False):
        torch.manual_seed(0)
        cfg = make_policy_config("baku", None, obs_dim=4, action_dim=2, n_tasks=2, task_conditioned=cond, steps=300,
                                 **TINY)
        pol = make_policy("baku", cfg)
        fit(pol, PolicyWindows(S, A, ends, 2, 4, episode_tasks=tasks), progress=False)
        errors[cond] = held_out_error(pol)
    (mse, right), (mse_none, right_none) = errors[True], errors[False]
    var = float(np.mean(sign_world(8, 12, 1)[1] ** 2))                    # the error of predicting 0
    assert mse < 0.25 * var and right > 0.9, errors
    assert mse_none > 0.7 * var and right_none < 0.65, errors


def test_film_variant_trains():
    S, A, ends, tasks = sign_world()
    torch.manual_seed(0)
    cfg = make_policy_config("baku", None, obs_dim=4, action_dim=2, n_tasks=2, task_film=True, steps=200, **TINY)
    pol = make_policy("baku", cfg)
    fit(pol, PolicyWindows(S, A, ends, 2, 4, episode_tasks=tasks), progress=False)
    assert held_out_error(pol)[1] > 0.85


def test_temporal_ensembling_equals_hand_computation():
    """(b) ACT's weights: the chunk from j steps ago proposes its action j; oldest first, w_i = exp(-k i)."""
    from dynamo.policies.deploy import ActionQueue

    p, k = 3, 0.5
    chunks = [np.array([[10.0 * t + i, -(10.0 * t + i)] for i in range(p)]) for t in range(6)]   # chunk t: (p, 2)

    class Q(ActionQueue):
        obs_horizon, action_horizon, ensemble_k = 1, 1, k

    q = Q()
    q.reset()
    predict = lambda hist: chunks[hist[-1]]            # noqa: E731  (the observation is the step t: chunk t)
    got = [q.next_action(t, predict) for t in range(6)]
    for t in range(6):
        props = [chunks[s][t - s] for s in range(max(0, t - p + 1), t + 1)]                     # oldest first
        w = np.exp(-k * np.arange(len(props)))
        want = (w[:, None] * np.stack(props)).sum(0) / w.sum()
        assert np.allclose(got[t], want, atol=1e-6), (t, got[t], want)
    assert np.allclose(got[0], chunks[0][0]) and len(q._chunks) == p
    # ensembling off: the queue executes action_horizon actions of each chunk, as before
    q2 = Q()
    q2.ensemble_k, q2.action_horizon = None, 2
    q2.reset()
    got = [q2.next_action(t, predict) for t in range(4)]
    assert np.allclose(np.stack(got), np.stack([chunks[0][0], chunks[0][1], chunks[2][0], chunks[2][1]]))  # re-planned at t=2


def test_cli_trains_deploys_ensembles_and_refuses_unknown_tasks(tmp_path, capsys):
    """(f) train-policy --policy baku on a store's tasks; (e) an unknown task is an error; the deployed policy's
    action is the ensemble of the head's chunks; eval-offline reports per task; export keeps the task and the
    ensembling; a store without tasks is refused in one line."""
    import dynamo
    from dynamo.cli import main
    from dynamo.eval.offline import evaluate_offline, format_report

    store = sign_store(tmp_path / "sign")
    out = tmp_path / "pol"
    sets = [f"--set={k}={json.dumps(v)}" for k, v in TINY.items()]
    rc = main(["train-policy", "--encoder", "state", "--data", str(store.path), "--policy", "baku", "--steps", "250",
               "--out", str(out), "--no-progress", "--set", "ensemble_k=0.3", *sets])
    assert rc == 0
    meta = json.loads((out / "policy.json").read_text())
    assert meta["task_names"] == TASKS and meta["config"]["n_tasks"] == 2 and meta["config"]["n_views"] == 1
    pol = dynamo.load_policy(out)
    ep = store.episode(1)                                                  # task 1: a = -s[:2]
    with pytest.raises(DynamoError, match="task-conditioned"):
        pol.act({"state": ep["state"][0]})
    for bad in (2, "push_up", -1):
        with pytest.raises(DynamoError, match="unknown task"):
            pol.set_task(bad)
    pol.reset()
    pol.set_task("Push the block to the right.")                         # by instruction, case and dot ignored
    assert pol.task == 1
    acts = np.stack([pol.act({"state": s}) for s in ep["state"][:6]])
    # by hand: the head's chunks at every step, ensembled with exp(-0.3 i)
    feats = torch.as_tensor(ep["state"][:6])
    chunks = [pol.model.act_chunk(torch.stack([feats[max(t - 1, 0)], feats[t]])[None], None, torch.tensor([1]))[0].numpy()
              for t in range(6)]
    for t in range(6):
        props = np.stack([chunks[s][t - s] for s in range(max(0, t - 3), t + 1)])
        w = np.exp(-0.3 * np.arange(len(props)))
        assert np.allclose(acts[t], (w[:, None] * props).sum(0) / w.sum(), atol=1e-5)
    assert np.mean(np.sign(acts) == np.sign(-ep["state"][:6, :2])) > 0.8
    pol.reset()
    pol.act({"state": ep["state"][0]}, task="push_left")                   # act(obs, task=...) by name
    assert pol.task == 0
    report = evaluate_offline(out, store.path, episodes=[10, 11], replan=True)
    assert set(report["per_task"]) == set(TASKS) and report["per_episode"][0]["task"] == "push_left"
    assert report["ratio"] < 0.5
    assert "task push_right: 1 episode(s)" in format_report(report)
    # export: the task is one more input, ensembling is kept; the runner acts as the deployed policy
    from dynamo.policies.export import load_exported

    assert main(["export", str(out), "--format", "torchscript", "--out", str(tmp_path / "baku.pt"), "--check"]) == 0
    run = load_exported(tmp_path / "baku.pt")
    assert run.meta["inputs"] == ["state", "task"] and run.meta["ensemble_k"] == 0.3
    run.set_task("push_right")
    pol.reset()
    pol.set_task(1)
    a = np.stack([run.act(state=s) for s in ep["state"][:5]])
    assert np.allclose(a, np.stack([pol.act({"state": s}) for s in ep["state"][:5]]), atol=1e-5)
    # a store without tasks: one line
    plain = sign_store(tmp_path / "plain", episodes=4, tasks=False)
    capsys.readouterr()
    rc = main(["train-policy", "--encoder", "state", "--data", str(plain.path), "--policy", "baku", "--steps", "5",
               "--out", str(tmp_path / "pol2"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and "no tasks" in err and "\n" not in err, err


class _TaskPolicy:
    """A task-conditioned stand-in: records the task it is given before each episode, acts with zeros."""

    seen: list = []

    class model:
        task_conditioned = True

    def reset(self):
        pass

    def set_task(self, task):
        _TaskPolicy.seen.append(task)

    def act(self, obs):
        return np.zeros(2, np.float32)


def test_rollout_hands_each_episode_its_task(monkeypatch):
    """The rollout harness gives a task-conditioned policy its episode's task (the env module's episode_task) and
    records it; an env without tasks refuses such a policy in one line."""
    import dynamo.envs.toy as toy
    from dynamo.eval import rollout

    assert rollout.task_conditioned(_TaskPolicy()) and not rollout.task_conditioned(rollout.RandomPolicy())
    with pytest.raises(DynamoError, match="no tasks"):
        rollout.evaluate("toy", _TaskPolicy, episodes=1, max_steps=2, progress=False)
    monkeypatch.setattr(toy, "episode_task", lambda env, seed: TASKS[seed % 2], raising=False)
    _TaskPolicy.seen = []
    r = rollout.evaluate("toy", _TaskPolicy, episodes=3, max_steps=2, progress=False)
    want = [TASKS[rollout.eval_seed(0, i) % 2] for i in range(3)]
    assert _TaskPolicy.seen == want and [e["task"] for e in r["episodes"]] == want


def _named_task_module(tasks=("b", "a", "b")):
    """A stand-in env module whose expert_episode names each episode's task (as the kitchen's does: no fixed table)
    from its seed; ``None`` entries have no task."""
    import types

    def expert_episode(seed, image_size):
        T, task = 2 + seed % 3, tasks[seed % len(tasks)]
        ep = {"frames": np.full((T, 1, image_size, image_size, 3), seed % 251, np.uint8),
              "state": np.full((T, 3), seed, np.float32), "action": np.zeros((T, 2), np.float32), "success": True,
              "metrics": {"success": True}}
        return ep if task is None else {**ep, "task": f"task {task}", "instruction": f"do {task}"}

    return types.SimpleNamespace(expert_episode=expert_episode)


def _collect_named(monkeypatch, module):
    from dynamo.envs import collect as C

    monkeypatch.setattr(C, "env_module", lambda name: module)
    monkeypatch.setattr(C, "_episode", lambda m, seed, size, *_: (seed, module.expert_episode(seed, size)))
    return lambda out, n=3: C.collect("toy", n, image_size=4, out=out, progress=False)


def test_collect_indexes_named_tasks_by_first_appearance_and_resumes_them(tmp_path, monkeypatch):
    """`collect` of an env whose episodes name their task: the table is the distinct tasks in order of first
    appearance; killed at any of its writes and rerun, the store (the attrs holding the table included) is the
    same file for file as an uninterrupted collection."""
    from kill_points import kill_anywhere_then_rerun

    from dynamo.policies.tasks import store_tasks

    run = _collect_named(monkeypatch, _named_task_module())
    index, names, instructions = store_tasks(run(tmp_path / "once.zarr"))
    assert names == ["task b", "task a"] and instructions == ["do b", "do a"] and list(index) == [0, 1, 0]
    for store in kill_anywhere_then_rerun(monkeypatch, tmp_path, lambda out: run(out, 2)):
        got = store_tasks(store)
        assert list(got[0]) == [0, 1] and got[1:] == (names, instructions)


def test_collect_refuses_episodes_with_and_without_a_task(tmp_path, monkeypatch):
    run = _collect_named(monkeypatch, _named_task_module(("a", None)))
    with pytest.raises(DynamoError, match="seed 1 has no task"):
        run(tmp_path / "mixed.zarr", 2)


def test_multitask_lerobot_imports_with_tasks(tmp_path):
    """(c) a multi-task LeRobot dataset (v2.1: episodes.jsonl; v3.0: tasks.parquet + task_index) keeps its tasks."""
    pytest.importorskip("pyarrow")
    pytest.importorskip("av")
    import fixtures_formats as F
    from dynamo.data.formats import import_dataset

    tasks = ["pick the cup", "open the drawer", "pick the cup"]
    F.make_lerobot_v21(tmp_path / "v21", tasks=tasks)
    s = import_dataset("lerobot", tmp_path / "v21", tmp_path / "v21.out", progress=False)
    assert list(s.episode_tasks()) == [0, 1, 0]
    assert s.attrs["task_names"] == ["pick the cup", "open the drawer"] == s.attrs["task_instructions"]
    F.make_lerobot_v30(tmp_path / "v30", tasks=tasks[::-1], episode_tasks=False)           # by task_index only
    s = import_dataset("lerobot", tmp_path / "v30", tmp_path / "v30.out", progress=False)
    assert list(s.episode_tasks()) == [0, 1, 0] and s.attrs["task_names"] == ["pick the cup", "open the drawer"]
    # the training split of eval-offline keeps them
    from dynamo.eval.offline import split_store

    tr = split_store(tmp_path / "v30.out", tmp_path / "v30.train", [1])
    assert list(tr.episode_tasks()) == [0, 0] and tr.attrs["task_names"] == s.attrs["task_names"]


def test_libero_hdf5_and_video_folder_tasks(tmp_path):
    pytest.importorskip("h5py")
    pytest.importorskip("av")
    import h5py

    import fixtures_formats as F
    from dynamo.data.formats import import_dataset

    (tmp_path / "libero").mkdir()
    for name, instr in (("put_the_bowl_on_the_plate", "put the bowl on the plate"), ("turn_on_the_stove", "turn on the stove")):
        path = tmp_path / "libero" / f"{name}_demo.hdf5"
        F.make_robomimic(path, lengths=(6, 5), suffix="_rgb")
        with h5py.File(path, "a") as f:
            f["data"].attrs["problem_info"] = json.dumps({"problem_name": "kitchen", "language_instruction": instr})
    s = import_dataset("hdf5", tmp_path / "libero", tmp_path / "libero.out", progress=False)
    assert list(s.episode_tasks()) == [0, 0, 1, 1]
    assert s.attrs["task_names"] == ["put_the_bowl_on_the_plate", "turn_on_the_stove"]
    assert s.attrs["task_instructions"] == ["put the bowl on the plate", "turn on the stove"]
    F.make_video_folder(tmp_path / "vid" / "wipe_table", lengths=(6, 5))
    F.make_video_folder(tmp_path / "vid" / "pour", lengths=(7,))
    s = import_dataset("video", tmp_path / "vid", tmp_path / "vid.out", progress=False)
    names = s.attrs["task_names"]
    assert sorted(names) == ["pour", "wipe_table"] and s.attrs["task_instructions"][names.index("wipe_table")] == "wipe table"
    assert [names[k] for k in s.episode_tasks()] == ["pour", "wipe_table", "wipe_table"]
    flat = tmp_path / "flat"
    F.make_video_folder(flat, lengths=(5,))
    assert import_dataset("video", flat, tmp_path / "flat.out", progress=False).episode_tasks() is None


def _tiny_sentence_model(root):
    """A 1-layer, 16-dim BERT with a 20-word WordPiece vocabulary, as a sentence-transformers folder (no hub)."""
    from sentence_transformers import SentenceTransformer
    try:
        from sentence_transformers.sentence_transformer.modules import Pooling, Transformer
    except ImportError:   # sentence-transformers < 6
        from sentence_transformers.models import Pooling, Transformer
    from transformers import BertConfig, BertModel, BertTokenizerFast

    words = sorted(set(" ".join(INSTRUCTIONS).split()) | {"open", "drawer"})
    tok = BertTokenizerFast(vocab={w: i for i, w in enumerate(["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", *words])})
    assert tok("push the block to the left")["input_ids"] != tok("push the block to the right")["input_ids"]
    torch.manual_seed(0)
    cfg = BertConfig(vocab_size=5 + len(words), hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                     intermediate_size=32, max_position_embeddings=32)
    BertModel(cfg).save_pretrained(root / "bert")
    tok.save_pretrained(root / "bert")
    SentenceTransformer(modules=[Transformer(str(root / "bert")), Pooling(16, "mean")],
                        device="cpu").save(str(root / "st"))
    return root / "st"


def test_sentence_transformers_task_encoder(tmp_path):
    """(d) --task-encoder DIR: the instructions' sentence embeddings are the policy's task table (a buffer), so
    deployment needs no sentence encoder; a missing folder is one line."""
    pytest.importorskip("sentence_transformers")
    import dynamo
    from dynamo.policies import train_policy
    from dynamo.policies.tasks import encode_instructions

    model_dir = _tiny_sentence_model(tmp_path / "enc")
    store = sign_store(tmp_path / "sign")
    out = tmp_path / "pol"
    summary = train_policy(store.path, "state", "baku", out, overrides={**TINY, "steps": 150, "task_encoder": str(model_dir)},
                           progress=False, tensorboard=False)
    assert summary["task_instructions"] == INSTRUCTIONS
    pol = dynamo.load_policy(out)
    assert pol.model.config.task_text_dim == 16
    want = encode_instructions(model_dir, INSTRUCTIONS)
    assert np.allclose(pol.model.task_text.numpy(), want, atol=1e-6) and not np.allclose(want[0], want[1])
    pol.set_task(INSTRUCTIONS[1])
    assert pol.act({"state": store.episode(1)["state"][0]}).shape == (2,)
    with pytest.raises(DynamoError, match="task_encoder"):
        train_policy(store.path, "state", "baku", tmp_path / "pol3",
                     overrides={**TINY, "steps": 5, "task_encoder": str(tmp_path / "nope")}, progress=False)


def test_bad_settings_are_one_line():
    for kw, what in ((dict(n_embd=30, n_head=4), "n_head"), (dict(goal_conditioned=True), "goal_conditioned"),
                     (dict(task_film=True, task_conditioned=False), "task_film"), (dict(ensemble_k=-1), "ensemble_k")):
        with pytest.raises(DynamoError, match=what) as e:
            make_policy("baku", make_policy_config("baku", None, obs_dim=4, action_dim=2, n_tasks=2, **kw))
        assert "\n" not in str(e.value)
