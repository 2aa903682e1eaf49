"""Deployable inference: act() on raw camera images, and TorchScript / ONNX exports that act like the Python policy."""

import json

import numpy as np
import pytest
import torch

import dynamo
from dynamo import DynamoError
from dynamo.cli import main


@pytest.fixture(scope="module")
def encoder_run(tmp_path_factory):
    from dynamo.encoders import SmallCNNEncoder, save_encoder

    torch.manual_seed(7)  # not test_policies' encoder: the embedding cache beside toy_store is keyed by weights, not precision
    run = tmp_path_factory.mktemp("enc") / "run"
    save_encoder(SmallCNNEncoder(embed_dim=16, width=8), run, {"arch": "small_cnn", "arch_kwargs": {"embed_dim": 16, "width": 8}})
    return run


@pytest.fixture
def fp32(monkeypatch):
    """The Python policy encodes under bf16 autocast on CPUs with AMX; exports are float32: compare in float32."""
    import dynamo.utils

    monkeypatch.setattr(dynamo.utils, "bf16_supported", lambda device: False)


def _train(store, run, out, policy, **overrides):
    from dynamo.policies import train_policy

    train_policy(store.path, str(run), policy, out, overrides=overrides, progress=False, tensorboard=False)
    return out


def _python_actions(pol_dir, ep, n, state=True):
    pol = dynamo.load_policy(pol_dir)
    pol.reset()
    return np.stack([pol.act(ep["frames"][t], ep["state"][t] if state else None) for t in range(n)])


@pytest.mark.parametrize("policy,overrides", [
    ("knn", {"k": 3}),                                                                       # VINN: h = 1, chunks of 8
    ("mlp", {"hidden_dim": 32, "depth": 2, "steps": 30, "obs_horizon": 3, "pred_horizon": 4, "action_horizon": 2,
             "proprio_dims": 2}),                                                            # history + proprioception
])
def test_torchscript_export_acts_like_python(tmp_path, toy_store, encoder_run, fp32, policy, overrides):
    from dynamo.policies.export import export_policy, load_exported

    pol = _train(toy_store, encoder_run, tmp_path / policy, policy, **overrides)
    out = tmp_path / f"{policy}.pt"
    meta = export_policy(pol, "torchscript", out)
    assert meta["inputs"] == (["images", "state"] if overrides.get("proprio_dims") else ["images"])
    assert meta["image_size"] == [32, 32] and meta["obs_horizon"] == overrides.get("obs_horizon", 1)
    assert json.loads((tmp_path / f"{policy}.pt.json").read_text()) == meta
    ep = toy_store.episode(2)
    want = _python_actions(pol, ep, 12)
    run = load_exported(out)
    got = np.stack([run.act(ep["frames"][t], ep["state"][t]) for t in range(12)])
    assert got.shape == want.shape == (12, 2)
    assert np.allclose(got, want, atol=1e-5), np.abs(got - want).max()
    # the bare module: history (h, V, H, W, 3) uint8 [+ state (h, k)] -> chunk (p, da); encode/predict kept apart
    m = torch.jit.load(str(out))
    h = meta["obs_horizon"]
    imgs = torch.from_numpy(np.repeat(ep["frames"][:1], h, 0))
    args = (imgs, torch.from_numpy(np.repeat(ep["state"][:1, :2], h, 0))) if "state" in meta["inputs"] else (imgs,)
    chunk = m(*args)
    assert tuple(chunk.shape) == (meta["pred_horizon"], 2)
    assert torch.allclose(m.predict(m.encode(*args)), chunk)
    assert np.allclose(chunk[: meta["action_horizon"]].numpy(), want[: meta["action_horizon"]], atol=1e-5)


def test_state_policy_with_proprio_exports_like_python(tmp_path, toy_store):
    """--encoder state with proprio_dims: the exported module takes the state alone and appends its first k dims
    itself, as the embedding cache and the deployed policy do (dynamo.data.features.feature_row)."""
    from dynamo.policies.export import check_export, export_policy, load_exported

    pol = _train(toy_store, "state", tmp_path / "mlp", "mlp", hidden_dim=32, depth=2, steps=30, proprio_dims=2)
    out = tmp_path / "mlp.pt"
    meta = export_policy(pol, "torchscript", out)
    assert meta["inputs"] == ["state"] and meta["obs_dim"] == toy_store.array("state").shape[1] + 2
    ep = toy_store.episode(1)
    want = _python_actions(pol, ep, 10)
    run = load_exported(out)
    got = np.stack([run.act(state=ep["state"][t]) for t in range(10)])
    assert np.allclose(got, want, atol=1e-6), np.abs(got - want).max()
    assert check_export(pol, out) < 1e-6


def test_onnx_export_acts_like_python(tmp_path, toy_store, encoder_run, fp32):
    pytest.importorskip("onnxscript")
    pytest.importorskip("onnxruntime")
    from dynamo.policies.export import export_policy, load_exported

    pol = _train(toy_store, encoder_run, tmp_path / "knn", "knn", k=3)
    export_policy(pol, "onnx", tmp_path / "knn.onnx")
    ep = toy_store.episode(5)
    want = _python_actions(pol, ep, 10)
    run = load_exported(tmp_path / "knn.onnx")
    got = np.stack([run.act(f) for f in ep["frames"][:10]])
    # onnxruntime's own float32 convolutions: ~1e-5 here, against actions of size ~3e-2
    assert np.allclose(got, want, atol=1e-4), np.abs(got - want).max()


def test_cli_export_and_check(tmp_path, toy_store, encoder_run, capsys):
    pol = _train(toy_store, encoder_run, tmp_path / "knn", "knn", k=1)
    capsys.readouterr()
    assert main(["export", str(pol), "--format", "torchscript", "--out", str(tmp_path / "p.pt"), "--check", "--json"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r["format"] == "torchscript" and r["policy"] == "knn" and r["check_max_abs_diff"] < 1e-5
    from dynamo.policies.export import read_meta

    (tmp_path / "p.pt.json").unlink()                       # the metadata also travels inside the TorchScript file
    assert read_meta(tmp_path / "p.pt")["cameras"] == ["img"]


def test_export_refuses_sampling_heads(tmp_path):
    from dynamo.policies import make_policy_config, make_policy, save_policy

    cfg = make_policy_config("vqbet", None)
    cfg.obs_dim, cfg.action_dim = 4, 2
    save_policy(make_policy("vqbet", cfg), tmp_path / "vq", {"encoder": "state"})
    assert main(["export", str(tmp_path / "vq"), "--out", str(tmp_path / "vq.pt")]) == 2
    assert not (tmp_path / "vq.pt").exists()


def test_act_on_named_cameras_in_store_order(tmp_path, encoder_run):
    """Two cameras imported as [front, wrist]: a dict in any key order is put back in that order; a wrong size is
    resized as the importer resizes; a missing camera or a wrong view count is a clear error."""
    from dynamo.data.images import resize_frame
    from dynamo.data.writer import write_store
    from dynamo.envs.toy import expert_episode

    def eps():
        for s in range(3):
            e = expert_episode(s, 32)
            fr = np.concatenate([e["frames"], e["frames"][:, :, ::-1]], 1)      # wrist: the scene upside down
            yield {"frames": fr, "state": e["state"], "action": e["action"]}

    store = write_store(tmp_path / "two", eps(), attrs={"cameras": ["front", "wrist"]})
    pol_dir = _train(store, encoder_run, tmp_path / "knn2", "knn", k=1)
    pol = dynamo.load_policy(pol_dir)
    assert pol.cameras == ["front", "wrist"]
    ep = store.episode(1)
    front, wrist = ep["frames"][4, 0], ep["frames"][4, 1]
    f_dict = pol.featurize({"wrist": wrist, "front": front})
    assert np.array_equal(f_dict, pol.featurize(np.stack([front, wrist])))
    assert not np.array_equal(f_dict, pol.featurize(np.stack([wrist, front])))
    big = np.asarray(torch.nn.functional.interpolate(torch.from_numpy(front).permute(2, 0, 1)[None].float(),
                                                     size=(64, 64)).round()[0].permute(1, 2, 0).to(torch.uint8))
    assert np.array_equal(pol.views({"front": big, "wrist": wrist})[0], resize_frame(big, (32, 32)))
    with pytest.raises(DynamoError, match="wrist"):
        pol.act({"front": front})
    with pytest.raises(DynamoError, match="2"):
        pol.act(front)


def test_offline_eval_matches_cameras_by_name(tmp_path, encoder_run, fp32):
    """A policy on the front camera alone, evaluated on demos recorded with [wrist, front]: frames are picked by
    camera name, so 1-NN on its own training demos replays their actions exactly."""
    from dynamo.data.writer import write_store
    from dynamo.envs.toy import expert_episode
    from dynamo.eval.offline import evaluate_offline

    demos = [expert_episode(s, 32) for s in range(3)]
    one = write_store(tmp_path / "front", ({"frames": e["frames"], "action": e["action"]} for e in demos),
                      attrs={"cameras": ["front"]})
    two = write_store(tmp_path / "both", ({"frames": np.concatenate([e["frames"][:, :, ::-1], e["frames"]], 1),
                                           "action": e["action"]} for e in demos), attrs={"cameras": ["wrist", "front"]})
    pol = _train(one, encoder_run, tmp_path / "knn", "knn", k=1)
    r = evaluate_offline(pol, two.path, episodes=[0, 2])
    assert r["mean"]["mse"] < 1e-10 < r["baseline"]["mse"]


def test_cli_export_into_an_unwritable_folder_is_one_line(tmp_path, toy_store, encoder_run, capsys, monkeypatch):
    """A read-only destination is refused before tracing, naming the folder (torch.jit's own error has no path)."""
    import os

    pol = _train(toy_store, encoder_run, tmp_path / "knn", "knn", k=1)
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, m, *a, **k: False if str(p) == str(ro) else real(p, m, *a, **k))
    capsys.readouterr()
    assert main(["export", str(pol), "--format", "torchscript", "--out", str(ro / "sub" / "p.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(ro) in err[0] and "cannot be written" in err[0], err
    assert not any(ro.iterdir())
