"""Offline evaluation on held-out demonstrations and the Allegro-style real-robot workflow, end to end.

The "recording" is a folder of per-episode mp4s + actions.npy, as a real robot would leave it; its frames come from
the toy world (structure to match on), its 4-dim action is the toy action plus the agent's absolute position (like
the Allegro's absolute arm pose / joint targets).
"""

import json

import numpy as np
import pytest
import torch

from dynamo import DynamoError
from dynamo.cli import main


def make_recording(root, n_demos=6, T=20, size=48, seed=100):
    from fixtures_formats import write_mp4

    from dynamo.envs.toy import expert_episode

    demos = []
    for e in range(n_demos):
        ep = expert_episode(seed + e, size)
        t = min(T, len(ep["action"]))
        frames = ep["frames"][:t, 0]                                                     # (t, S, S, 3)
        action = np.concatenate([ep["action"][:t], ep["state"][:t, :2]], 1).astype(np.float32)  # (t, 4)
        d = root / f"demo_{e}"
        write_mp4(d / "front.mp4", frames, fps=4)
        np.save(d / "actions.npy", action)
        demos.append({"frames": frames, "action": action})
    return demos


def imagenet_like_weights(path, seed=0):
    """A random ResNet18 state dict in torchvision's layout (what `imagenet:PATH` reads), fc included."""
    import torchvision

    torch.manual_seed(seed)
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), path)
    return path


@pytest.fixture(scope="module")
def workflow(tmp_path_factory):
    """import video -> split -> DynaMo fine-tune from 'ImageNet' -> kNN on the frozen encoder -> eval-offline."""
    d = tmp_path_factory.mktemp("allegro")
    demos = make_recording(d / "recording")
    data, train, run, pol, rep = d / "data", d / "train", d / "run", d / "knn", d / "report"
    assert main(["import", "video", str(d / "recording"), "--out", str(data), "--image-size", "32", "--no-progress"]) == 0
    assert main(["eval-offline", "--data", str(data), "--holdout", "2", "--write-train", str(train)]) == 0
    w = imagenet_like_weights(d / "resnet18.pth", seed=123)   # not `random:0`'s init, so the test can tell them apart
    assert main(["pretrain", "--data", str(train), "--preset", "allegro_ft", "--init", f"imagenet:{w}", "--steps", "3",
                 "--batch-size", "4", "--set", "val_fraction=0", "--out", str(run), "--no-progress"]) == 0
    assert main(["train-policy", "--encoder", str(run), "--data", str(train), "--policy", "knn", "--out", str(pol),
                 "--no-progress"]) == 0
    return {"dir": d, "demos": demos, "data": data, "train": train, "run": run, "policy": pol, "report": rep}


def test_workflow_end_to_end(workflow, capsys):
    w = workflow
    from dynamo.data.store import EpisodeStore

    train = EpisodeStore(w["train"])
    assert train.n_episodes == 4 and train.attrs["episodes"] == [0, 1, 2, 3]
    assert train.attrs["cameras"] == ["front"]
    meta = json.loads((w["policy"] / "policy.json").read_text())
    assert meta["cameras"] == ["front"] and meta["image_size"] == [32, 32]
    enc = json.loads((w["run"] / "encoder.json").read_text())
    assert enc["preset"] == "allegro_ft"
    # fine-tuned from the given weights (lr 1e-5, 3 steps: still close to them), not from a random init
    from safetensors.torch import load_file

    tuned = load_file(str(w["run"] / "encoder.safetensors"))["net.conv1.weight"]
    init = torch.load(w["dir"] / "resnet18.pth", weights_only=True)["conv1.weight"]
    from dynamo.encoders import load_encoder

    rand = load_encoder("random").state_dict()["net.conv1.weight"]
    assert (tuned - init).abs().max() < 1e-2 < (tuned - rand).abs().max()

    capsys.readouterr()
    rc = main(["eval-offline", "--policy", str(w["policy"]), "--data", str(w["data"]), "--holdout", "2",
               "--out", str(w["report"]), "--no-progress", "--json"])
    assert rc == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r["episodes"] == [4, 5] and r["held_out"] is True and r["train_overlap"] == []
    assert [row["steps"] for row in r["per_episode"]] == [len(w["demos"][4]["action"]), len(w["demos"][5]["action"])]
    da = 4
    for row in r["per_episode"]:
        assert len(row["mse_per_dim"]) == da and np.isclose(row["mse"], np.mean(row["mse_per_dim"]))
        assert row["baseline_mse"] > 0 and np.isfinite(row["mse"])
    # the report's mean is the mean over episodes; the baseline is the training demos' mean action
    assert np.allclose(r["mean"]["mse_per_dim"], np.mean([row["mse_per_dim"] for row in r["per_episode"]], 0))
    train_mean = np.concatenate([w["demos"][e]["action"] for e in range(4)]).mean(0)
    assert np.allclose(r["baseline"]["action"], train_mean, atol=1e-6)
    # the held-out baseline MSE, recomputed by hand from the recorded actions
    true = w["demos"][4]["action"]
    assert np.isclose(r["per_episode"][0]["baseline_mse"], ((true - train_mean) ** 2).mean(), rtol=1e-5)
    # plots: real PNGs, one per held-out episode + the per-dimension summary; nothing temporary left behind
    # (and the mark of the folder eval-offline made, dynamo.outputs)
    files = sorted(p.name for p in w["report"].iterdir() if p.name != ".dynamo-output.json")
    assert files == ["episode_004.png", "episode_005.png", "mse_per_dim.png", "report.json"]
    for f in files[:3]:
        assert (w["report"] / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in w["dir"].iterdir() if ".tmp" in p.name]


def test_deploy_on_raw_camera_frames_matches_imported(workflow):
    """A robot loop hands act() the camera's own frames (48 px here); they are resized like the importer did, so the
    actions equal those on the imported (32 px) store frames."""
    import dynamo
    from dynamo.data.formats.video import read_video
    from dynamo.data.store import EpisodeStore

    w = workflow
    pol = dynamo.load_policy(w["policy"])
    raw = read_video(w["dir"] / "recording" / "demo_4" / "front.mp4")           # (T, 48, 48, 3) as decoded
    assert raw.shape[1:3] == (48, 48)
    stored = EpisodeStore(w["data"]).episode(4)["frames"]                         # (T, 1, 32, 32, 3)
    pol.reset()
    a_raw = np.stack([pol.act({"front": f}) for f in raw[:10]])                   # dict of camera name -> image
    pol.reset()
    a_store = np.stack([pol.act(f) for f in stored[:10]])                        # (V, H, W, 3) array
    assert a_raw.shape == (10, 4) and a_raw.dtype == np.float32
    assert np.array_equal(a_raw, a_store)
    with pytest.raises(DynamoError, match="wrist"):
        pol.act({"wrist": raw[0], "top": raw[0]})


def test_replay_alignment_on_training_episodes(tmp_path, toy_store, capsys):
    """1-NN on the state, evaluated on episodes it was trained on: chunks executed open-loop reproduce the recorded
    actions exactly (an off-by-one between observations and actions would not), and the report says not held out."""
    from dynamo.eval.offline import evaluate_offline

    pol = tmp_path / "pol"
    assert main(["train-policy", "--encoder", "state", "--data", str(toy_store.path), "--policy", "knn", "--set", "k=1",
                 "--out", str(pol), "--no-progress"]) == 0
    for replan in (False, True):
        r = evaluate_offline(pol, toy_store.path, episodes=[1, 6], replan=replan)
        assert r["mean"]["mse"] < 1e-10 and r["baseline"]["mse"] > 1e-5
        assert r["train_overlap"] == [1, 6] and r["held_out"] is False
        assert r["action_horizon"] == (1 if replan else 8)
    capsys.readouterr()
    main(["eval-offline", "--policy", str(pol), "--data", str(toy_store.path), "--episodes", "3"])
    assert "not held out" in capsys.readouterr().out


def test_metrics_and_episode_selection():
    from dynamo.eval.offline import format_episodes, held_out_episodes, mse_per_dim, parse_episodes

    pred = np.array([[0.0, 1.0], [2.0, 1.0]])
    true = np.array([[1.0, 1.0], [0.0, 3.0]])
    assert np.allclose(mse_per_dim(pred, true), [(1 + 4) / 2, (0 + 4) / 2])
    assert parse_episodes("5,6") == [5, 6] and parse_episodes("3-5") == [3, 4, 5] and parse_episodes(None) is None
    assert format_episodes([7, 0, 1, 2, 5, 8]) == "0-2,5,7-8" and format_episodes(range(950)) == "0-949"
    assert parse_episodes(format_episodes([0, 1, 2, 5, 7, 8, 11])) == [0, 1, 2, 5, 7, 8, 11]
    assert held_out_episodes(7, holdout=2) == [5, 6] and held_out_episodes(7) == [6]
    assert held_out_episodes(7, episodes=[6, 5, 5]) == [5, 6]
    with pytest.raises(DynamoError, match="0..6"):
        held_out_episodes(7, episodes=[7])
    with pytest.raises(DynamoError, match="--holdout"):
        held_out_episodes(3, holdout=4)
    with pytest.raises(DynamoError, match="episode indices"):
        parse_episodes("a,b")


def test_cli_errors(tmp_path, toy_store, capsys):
    assert main(["eval-offline", "--data", str(toy_store.path)]) == 2
    assert "--policy" in capsys.readouterr().err
    assert main(["eval-offline", "--policy", str(tmp_path / "nope"), "--data", str(toy_store.path)]) == 2
    assert "not a policy folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["eval-offline", "--data", str(toy_store.path), "--episodes", "1", "--holdout", "2"])


def test_format_report_prints_the_per_task_lines_of_at_most_ten_tasks():
    from dynamo.eval.offline import format_report

    def report(n_tasks):
        per_task = {f"t{i}": {"episodes": [i], "mse": 1.0, "baseline_mse": 2.0, "ratio": 0.5} for i in range(n_tasks)}
        return {"per_episode": [{"episode": 0, "steps": 3, "mse": 1.0, "baseline_mse": 2.0, "ratio": 0.5}],
                "mean": {"mse": 1.0, "mse_per_dim": [1.0]}, "baseline": {"mse": 2.0, "mse_per_dim": [2.0]},
                "ratio": 0.5, "action_names": ["a0"], "per_task": per_task}

    lines = format_report(report(10)).splitlines()
    assert [ln for ln in lines if ln.startswith("task ")] == [f"task t{i}: 1 episode(s), mse 1, baseline 2, ratio 0.500"
                                                               for i in range(10)]
    lines = format_report(report(11)).splitlines()
    assert "11 tasks: per-task numbers in --out/--json" in lines and not [ln for ln in lines if ln.startswith("task ")]
