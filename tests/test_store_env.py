"""The store knows its env: train-policy, probe and eval-offline take the env (and with it the policy's preset row)
from the store's recorded ``env`` when --env is not given, say so in one line, refuse a --env that contradicts it
(unless --preset names the row), and keep the generic defaults for a store that records none (an imported one)."""

import json

import pytest

from dynamo import DynamoError
from dynamo.cli import main

# numbers that differ from kNN's generic defaults in every field its Push-T row sets
PUSHT_KNN = {"k": 1, "pred_horizon": 12, "action_horizon": 12}


def _store(path, env):
    """A tiny toy-world store whose attrs record ``env`` (None: no env attr, as an imported dataset's)."""
    from dynamo.data.writer import write_store
    from dynamo.envs.toy import expert_episode

    eps = (expert_episode(i, 16) for i in range(3))
    attrs = {"image_size": 16, **({"env": env} if env else {})}
    return write_store(path, ({"frames": e["frames"], "state": e["state"], "action": e["action"]} for e in eps),
                       attrs=attrs)


def _train(data, out, *extra):
    return main(["train-policy", "--encoder", "state", "--data", str(data), "--policy", "knn", "--out", str(out),
                 "--no-progress", *extra])


def _meta(out) -> dict:
    return json.loads((out / "policy.json").read_text())


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    root = tmp_path_factory.mktemp("envs")
    return {"pusht": _store(root / "pusht", "pusht").path, "none": _store(root / "imported", None).path}


def test_train_policy_takes_the_env_from_the_store(tmp_path, stores, capsys):
    """No --env on a Push-T store: policy.json records env and preset pusht, and the config is the one --env pusht
    gives (the calibrated row, not the generic defaults: the user's 0.108 vs 0.40)."""
    assert _train(stores["pusht"], tmp_path / "implicit") == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert line == "env: pusht (from the store's attributes), preset: pusht"
    assert _train(stores["pusht"], tmp_path / "explicit", "--env", "pusht") == 0
    assert capsys.readouterr().out.splitlines()[0] == "env: pusht (from --env), preset: pusht"
    a, b = _meta(tmp_path / "implicit"), _meta(tmp_path / "explicit")
    assert a["config"] == b["config"] and (a["env"], a["preset"]) == (b["env"], b["preset"]) == ("pusht", "pusht")
    assert {k: a["config"][k] for k in PUSHT_KNN} == PUSHT_KNN


def test_contradicting_env_is_refused_unless_the_preset_is_named(tmp_path, stores, capsys):
    assert _train(stores["pusht"], tmp_path / "p", "--env", "toy_fixed") == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert "--env toy_fixed" in err and "records env 'pusht'" in err and "--preset" in err
    assert not (tmp_path / "p" / "policy.json").exists()
    # asked for on purpose: the env and its row are the user's
    assert _train(stores["pusht"], tmp_path / "q", "--env", "toy_fixed", "--preset", "toy_fixed") == 0
    assert capsys.readouterr().out.splitlines()[0] == "env: toy_fixed (from --env), preset: toy_fixed (from --preset)"
    assert (_meta(tmp_path / "q")["env"], _meta(tmp_path / "q")["preset"]) == ("toy_fixed", "toy_fixed")


def test_store_without_env_keeps_the_generic_defaults(tmp_path, stores, capsys):
    from dynamo.policies.factory import make_policy_config

    assert _train(stores["none"], tmp_path / "p") == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == ("env: none (the store records no env, as an imported dataset): the generic defaults, "
                        "no preset")
    meta = _meta(tmp_path / "p")
    assert meta["env"] is None and meta["preset"] is None
    defaults = make_policy_config("knn")
    assert {k: meta["config"][k] for k in PUSHT_KNN} == {k: getattr(defaults, k) for k in PUSHT_KNN} != PUSHT_KNN
    # an env named for it is used as given (nothing recorded to contradict)
    assert _train(stores["none"], tmp_path / "q", "--env", "pusht") == 0
    assert capsys.readouterr().out.splitlines()[0] == "env: pusht (from --env), preset: pusht"
    # --preset none: the defaults on a store that records an env
    assert _train(stores["pusht"], tmp_path / "r", "--preset", "none") == 0
    assert capsys.readouterr().out.splitlines()[0] == ("env: pusht (from the store's attributes), "
                                                       "preset: none (--preset none: the policy's defaults)")
    assert _meta(tmp_path / "r")["config"] == meta["config"] and _meta(tmp_path / "r")["env"] == "pusht"


def test_library_train_policy_resolves_the_same_way(tmp_path, stores):
    from dynamo.policies import train_policy

    s = train_policy(stores["pusht"], "state", "knn", tmp_path / "p", progress=False, tensorboard=False)
    assert (s["env"], s["preset"]) == ("pusht", "pusht")
    with pytest.raises(DynamoError, match="records env 'pusht'"):
        train_policy(stores["pusht"], "state", "knn", tmp_path / "q", env="kitchen", progress=False)


def test_probe_and_eval_offline_say_the_env(tmp_path, stores, capsys):
    from dynamo.data.store import EpisodeStore

    assert main(["probe", "--encoder", "random", "--data", str(stores["pusht"]), "--k", "2",
                 "--val-fraction", "0.34", "--json"]) == 0
    out = capsys.readouterr().out
    assert "env: pusht (from the store's attributes)" in out.splitlines()
    assert json.loads(out.splitlines()[-1])["env"] == "pusht"
    assert main(["probe", "--encoder", "random", "--data", str(stores["pusht"]), "--env", "kitchen"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "records env 'pusht'" in err and "--preset" not in err

    assert _train(stores["pusht"], tmp_path / "pol") == 0
    capsys.readouterr()
    assert main(["eval-offline", "--policy", str(tmp_path / "pol"), "--data", str(stores["pusht"]), "--no-plots",
                 "--no-progress"]) == 0
    assert "env: pusht (from the store's attributes), preset: pusht (the policy's)" in capsys.readouterr().out
    # a policy of another env on these demonstrations: one line (the action dims agree, the numbers would not mean much)
    other = _store(tmp_path / "toy_fixed", "toy_fixed").path
    assert EpisodeStore(other).attrs["env"] == "toy_fixed"
    assert main(["eval-offline", "--policy", str(tmp_path / "pol"), "--data", str(other), "--no-plots",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "trained for env 'pusht'" in err and "records env 'toy_fixed'" in err


def test_eval_offline_compares_only_a_recorded_env_that_is_an_env(tmp_path, stores):
    """Older policies recorded their preset as ``env`` (pusht-paper, libero): not an env, so not a contradiction."""
    from dynamo.data.store import EpisodeStore
    from dynamo.eval.offline import policy_store_env

    store = EpisodeStore(stores["pusht"])
    elsewhere = str(tmp_path / "other-store")
    for preset in ("pusht-paper", "libero"):
        assert policy_store_env({"env": preset, "data": elsewhere}, store, "pol")[0] == "pusht"
    with pytest.raises(DynamoError, match="trained for env 'toy_fixed'"):
        policy_store_env({"env": "toy_fixed", "data": elsewhere}, store, "pol")


def test_reproduce_records_the_stores_env_and_only_the_budgets_row(tmp_path, stores):
    """reproduce's policy stage: env = the store's (it used to record the preset's name, e.g. 'libero'), the
    budget's row where the policy has one, else the generic defaults (never the env's row unasked: the stage key
    hashes the budget's row, so a silently different config would pass as cached)."""
    from dynamo.experiments.reproduce import _policy
    from dynamo.policies.factory import make_policy_config

    defaults = make_policy_config("knn")
    for name, preset, want_preset, want in (("row", "pusht", "pusht", PUSHT_KNN),
                                            ("none", None, None, None), ("missing", "kitchen", None, None)):
        _policy(stores["pusht"], "state", "knn", tmp_path / name, "pusht", preset, {}, "cpu", False)
        meta = _meta(tmp_path / name)
        assert (meta["env"], meta["preset"]) == ("pusht", want_preset), name
        got = {k: meta["config"][k] for k in PUSHT_KNN}
        assert got == (want or {k: getattr(defaults, k) for k in PUSHT_KNN}), name
