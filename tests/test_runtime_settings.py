"""Run-time settings of a trained policy (``dynamo eval --set``, ``load_policy(overrides=)``): VQ-BeT's code sampling
temperature and the executed action horizon change what the loaded policy does; fields that shape the weights are
refused in one line; the report records what was changed."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dynamo import DynamoError
from dynamo.cli import main
from dynamo.policies.deploy import load_policy
from dynamo.policies.factory import make_policy, make_policy_config
from dynamo.policies.pretrained import save_policy


@pytest.fixture()
def vqbet_dir(tmp_path):
    """A small untrained VQ-BeT on a 5-D state with 2-D actions (pusht's shapes), saved as train-policy would."""
    cfg = make_policy_config("vqbet", None, n_layer=1, n_head=2, n_embd=16, vq_dim=8, vq_hidden=16,
                             obs_horizon=2, pred_horizon=3, action_horizon=3)
    cfg.obs_dim, cfg.action_dim = 5, 2
    torch.manual_seed(0)
    pol = make_policy("vqbet", cfg)         # untrained: near-uniform code logits, a distinct offset per code
    save_policy(pol, tmp_path / "vq", {"encoder": "state", "env": "pusht"})
    return tmp_path / "vq"


def _chunks(dep, n=12):
    x = torch.randn(1, 2, 5, generator=torch.Generator().manual_seed(1))
    return [dep.model.act_chunk(x)[0] for _ in range(n)]


def test_temperature_zero_makes_vqbet_deterministic_and_is_reported(vqbet_dir):
    sampled = _chunks(load_policy(vqbet_dir))
    assert any(not torch.equal(sampled[0], c) for c in sampled[1:])        # temperature 1 samples codes
    dep = load_policy(vqbet_dir, overrides={"temperature": 0.0})
    assert dep.model.config.temperature == 0.0 and dep.meta["overrides"] == {"temperature": 0.0}
    argmax = _chunks(dep)
    assert all(torch.equal(argmax[0], c) for c in argmax[1:])
    # it is the argmax codes' chunk: decode(argmax codes) + their offsets
    m = dep.model
    x = torch.randn(1, 2, 5, generator=torch.Generator().manual_seed(1))
    y = m._trunk(m.obs_norm(x), None)[:, -1]
    logits, offsets = m._logits(y), m._offsets(y)
    codes = logits.argmax(-1)
    g = torch.arange(m.config.vq_groups)
    want = m.vqvae.decode(codes) + offsets[torch.arange(1)[:, None], g[None], codes].sum(1)
    torch.testing.assert_close(argmax[0], m.action_norm.unnormalize(want)[0])
    assert json.loads((vqbet_dir / "policy.json").read_text())["config"]["temperature"] == 1.0  # the folder is kept


def test_start_temperature_holds_for_the_first_start_steps_of_each_episode(vqbet_dir):
    """The first `start_steps` actions of an episode are chosen at `start_temperature`, the rest at `temperature`,
    counted again from reset(); by default (None) the temperature is the same throughout."""
    dep = load_policy(vqbet_dir, overrides={"temperature": 0.0, "start_temperature": 1.0, "start_steps": 4})
    dep.action_horizon = 1                                   # one prediction per action: the step is each query's
    seen = []
    choose = dep.model.choose_codes
    dep.model.choose_codes = lambda y, t, generator=None: seen.append(t) or choose(y, t, generator)
    obs = np.zeros(5, np.float32)
    for episode in range(2):
        dep.reset()
        for _ in range(7):
            dep.act({"state": obs})
    assert seen == [1.0] * 4 + [0.0] * 3 + [1.0] * 4 + [0.0] * 3
    # the temperature decides the codes: argmax after the start is deterministic, the start samples
    dep.model.choose_codes = choose
    x = torch.randn(1, 2, 5, generator=torch.Generator().manual_seed(1))
    dep.model.episode_step = 0
    start = [dep.model.act_chunk(x)[0] for _ in range(12)]
    dep.model.episode_step = 4
    later = [dep.model.act_chunk(x)[0] for _ in range(12)]
    assert any(not torch.equal(start[0], c) for c in start[1:])
    assert all(torch.equal(later[0], c) for c in later[1:])
    plain = load_policy(vqbet_dir, overrides={"temperature": 0.0})
    assert plain.model.config.start_temperature is None
    seen.clear()
    plain.model.choose_codes = lambda y, t, generator=None: seen.append(t) or choose(y, t, generator)
    plain.action_horizon = 1
    for _ in range(3):
        plain.act({"state": obs})
    assert seen == [0.0] * 3


class LoggedPolicy:
    """A policy factory (picklable, for spawned workers): the policy folder loaded, each (state, action) it takes
    appended to a file of its process under ``log``."""

    def __init__(self, path, log):
        self.path, self.log = str(path), str(log)

    def __call__(self):
        import os
        from pathlib import Path

        dep = load_policy(self.path)
        act, log = dep.act, Path(self.log) / f"{os.getpid()}.txt"

        def logged(obs, *a, **k):
            action = act(obs, *a, **k)
            with open(log, "a") as f:
                f.write(f"{np.round(obs['state'], 5).tolist()} {np.round(action, 5).tolist()}\n")
            return action

        dep.act = logged
        return dep


def test_an_evaluation_of_a_sampling_policy_repeats_whatever_the_workers(vqbet_dir, tmp_path):
    """torch is seeded with each episode's seed: evaluations of VQ-BeT at temperature 1 (codes sampled every chunk)
    take the same actions in the same states, in one worker or two; another evaluation seed takes others."""
    from dynamo.eval.rollout import evaluate

    def run(name, workers, seed=0):
        (tmp_path / name).mkdir()
        evaluate("pusht", LoggedPolicy(vqbet_dir, tmp_path / name), 2, seed=seed, workers=workers, image_size=16,
                 max_steps=15, progress=False)
        return sorted(line for f in (tmp_path / name).glob("*.txt") for line in f.read_text().splitlines())

    first = run("a", 1)
    assert len(first) == 30
    assert run("b", 1) == first and run("c", 2) == first
    # without the seeding the draws differ: one episode's states, acted on twice from different generator states
    dep = load_policy(vqbet_dir)
    x = torch.randn(1, 2, 5, generator=torch.Generator().manual_seed(1))
    draws = []
    for s in (0, 0, 1):
        torch.manual_seed(s)
        draws.append(torch.cat([dep.model.act_chunk(x)[0] for _ in range(8)]))
    assert torch.equal(draws[0], draws[1]) and not torch.equal(draws[0], draws[2])


def test_an_offline_replay_of_a_sampling_policy_repeats(vqbet_dir):
    """eval-offline's replay seeds torch with the episode index: VQ-BeT at temperature 1 predicts the same actions on
    every replay of an episode, other ones on another episode's seed, and the caller's generator is left as it was."""
    from dynamo.eval.offline import replay_episode

    rng = np.random.default_rng(0)
    ep = {"frames": np.zeros((20, 1, 8, 8, 3), np.uint8), "state": rng.normal(size=(20, 5)).astype(np.float32),
          "action": rng.normal(size=(20, 2)).astype(np.float32)}

    class Store:
        attrs, views = {}, ["img"]

        def episode(self, e):
            return ep

    dep = load_policy(vqbet_dir)
    torch.manual_seed(7)
    before = torch.rand(3)
    torch.manual_seed(7)
    a = replay_episode(dep, Store(), 3)[0]
    assert torch.equal(torch.rand(3), before)                    # the caller's generator: untouched by the replay
    assert np.array_equal(replay_episode(dep, Store(), 3)[0], a)
    assert not np.array_equal(replay_episode(dep, Store(), 4)[0], a)    # the same frames, another episode's draws


def test_action_horizon_override_changes_how_often_the_policy_is_queried(vqbet_dir):
    calls = []
    for h in (3, 1):
        dep = load_policy(vqbet_dir, overrides={"action_horizon": h})
        n = 0

        def predict(hist, _dep=dep):
            nonlocal n
            n += 1
            return _dep._predict(hist)

        dep.reset()
        for _ in range(6):
            dep.next_action(torch.zeros(5), predict)
        calls.append(n)
    assert calls == [2, 6]


@pytest.mark.parametrize("overrides,words", [
    ({"n_layer": 2}, ["--set n_layer", "not a run-time setting", "temperature"]),
    ({"temperature": "hot"}, ["temperature"]),
    ({"temperature": -1.0}, ["temperature"]),
    ({"start_steps": -2}, ["start_steps"]),
    ({"start_temperature": "warm"}, ["start_temperature"]),
    ({"action_horizon": 4}, ["action_horizon", "pred_horizon=3"]),
])
def test_weights_fields_and_bad_values_are_refused(vqbet_dir, overrides, words):
    with pytest.raises(DynamoError) as e:
        load_policy(vqbet_dir, overrides=overrides)
    assert all(w in str(e.value) for w in words), str(e.value)


def test_cli_eval_set_is_recorded_and_a_weights_field_exits_2(vqbet_dir, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(vqbet_dir), "--episodes", "1", "--max-steps", "4", "--image-size", "16",
                 "--set", "temperature=0", "--out", str(out), "--no-progress", "--json"]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["overrides"] == {"temperature": 0} and s["steps"] == 4
    assert json.loads(out.read_text())["summary"]["overrides"] == {"temperature": 0}
    assert main(["eval", "--policy", str(vqbet_dir), "--episodes", "1", "--set", "n_layer=2", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--set n_layer" in err[0] and "Traceback" not in err[0]
    assert main(["eval", "--policy", "random", "--episodes", "1", "--set", "temperature=0"]) == 2
    assert "no settings" in capsys.readouterr().err


def test_cli_eval_offline_set_is_recorded(vqbet_dir, tmp_path, capsys):
    from dynamo.data.writer import write_store

    rng = np.random.default_rng(0)
    eps = [{"frames": rng.integers(0, 255, (6, 1, 8, 8, 3), dtype=np.uint8),
            "state": rng.normal(size=(6, 5)).astype(np.float32),
            "action": rng.normal(size=(6, 2)).astype(np.float32)} for _ in range(2)]
    write_store(tmp_path / "data", eps, attrs={"env": "pusht"})
    assert main(["eval-offline", "--policy", str(vqbet_dir), "--data", str(tmp_path / "data"), "--set",
                 "temperature=0", "--no-progress", "--json"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r["overrides"] == {"temperature": 0}
