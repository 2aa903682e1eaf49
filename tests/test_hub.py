"""Hub-aware loading, tested offline against caches written in each library's own layout:

- ``--encoder imagenet`` / ``--init imagenet`` (no path): torchvision's weights API, ``ResNet18_Weights.IMAGENET1K_V1``,
  whose file torch.hub keeps in ``$TORCH_HOME/hub/checkpoints/<the url's file name>``. torchvision's builders pass
  ``check_hash=True``, and torch.hub checks the sha256 prefix in the name (``f37072fd``) only when it downloads: a
  file already in the cache is used as it is, so a test file of another content stands in for the real one.
- ``dynamo import lerobot ORG/NAME``: ``huggingface_hub.snapshot_download`` reading ``HF_HUB_CACHE``
  (``datasets--ORG--NAME/refs/main`` -> ``snapshots/<commit>/``) with ``HF_HUB_OFFLINE=1``. huggingface_hub reads
  both variables when it is imported, so those runs are subprocesses.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dynamo import DynamoError
from dynamo.cli import main

COMMIT = "0123456789abcdef0123456789abcdef01234567"


# ---- torchvision / torch.hub ---------------------------------------------------------------------------------
def _torch_cache(torch_home: Path) -> Path:
    """A ResNet18 state dict (seeded random init, fc included) where torch.hub caches ResNet18_Weights.IMAGENET1K_V1."""
    import torchvision
    from torchvision.models import ResNet18_Weights

    name = ResNet18_Weights.IMAGENET1K_V1.url.rsplit("/", 1)[-1]
    assert name == "resnet18-f37072fd.pth"
    path = torch_home / "hub" / "checkpoints" / name
    path.parent.mkdir(parents=True)
    torch.manual_seed(3)
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), path)
    return path


def _no_network(monkeypatch):
    """Downloads fail as they do offline (whether or not this machine has a network)."""
    from urllib.error import URLError

    def refuse(url, dst, *a, **k):
        raise URLError("[Errno -2] Name or service not known")

    monkeypatch.setattr(torch.hub, "download_url_to_file", refuse)


def test_imagenet_without_path_reads_torch_hubs_cache(tmp_path, monkeypatch):
    from dynamo.encoders import load_encoder

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "th"))
    _no_network(monkeypatch)
    path = _torch_cache(tmp_path / "th")
    hub, local = load_encoder("imagenet"), load_encoder(f"imagenet:{path}")
    assert hub.weights_hash == local.weights_hash          # one file, one embedding cache key
    sd = torch.load(path, weights_only=True)
    assert torch.equal(hub.net.conv1.weight, sd["conv1.weight"]) and torch.equal(hub.net.layer4[1].bn2.bias, sd["layer4.1.bn2.bias"])
    x = torch.randint(0, 255, (2, 3, 32, 32), dtype=torch.uint8)
    with torch.no_grad():
        assert torch.equal(hub(x), local(x))


def test_init_imagenet_fine_tunes_from_the_cache(tmp_path, monkeypatch, toy_store):
    """pretrain --init imagenet: the trainer's encoder starts from the cached file."""
    from dynamo.config import make_config
    from dynamo.train import Trainer

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "th"))
    _no_network(monkeypatch)
    path = _torch_cache(tmp_path / "th")
    cfg = make_config("pusht", {"init": "imagenet", "steps": 1, "batch_size": 2}, method_defaults=True)
    tr = Trainer(cfg, toy_store.path, tmp_path / "run", device="cpu", progress=False)
    sd = torch.load(path, weights_only=True)
    assert torch.equal(tr.objective.encoder.net.conv1.weight.detach(), sd["conv1.weight"])


def test_imagenet_offline_without_cache_is_one_line(tmp_path, monkeypatch, toy_store, capsys):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty"))
    _no_network(monkeypatch)
    assert main(["probe", "--encoder", "imagenet", "--data", str(toy_store.path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert "resnet18-f37072fd.pth is not in torch.hub's cache" in err and "imagenet:PATH" in err
    from dynamo.encoders import load_encoder

    with pytest.raises(DynamoError, match="pass a local file instead: imagenet:PATH"):
        load_encoder("imagenet")
    assert not list((tmp_path / "empty").rglob("*.pth"))


# ---- huggingface_hub --------------------------------------------------------------------------------------------
def _hf_cache(cache: Path, repo_id: str) -> tuple[Path, list]:
    """A tiny LeRobot v2.1 dataset as huggingface_hub caches a dataset repo at ``main``."""
    import fixtures_formats as F

    repo = cache / f"datasets--{repo_id.replace('/', '--')}"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(COMMIT)
    eps = F.make_lerobot_v21(repo / "snapshots" / COMMIT, lengths=(6, 5), image_dtype="image")
    return repo / "snapshots" / COMMIT, eps


def _dynamo(args, cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_CACHE": str(cache), "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    env.pop("HF_HOME", None)
    return subprocess.run([sys.executable, "-m", "dynamo", *args], env=env, capture_output=True, text=True, timeout=300)


def test_import_lerobot_repo_id_from_the_hf_cache_offline(tmp_path):
    pytest.importorskip("huggingface_hub")
    pytest.importorskip("pyarrow")
    from dynamo.data.store import EpisodeStore

    snap, eps = _hf_cache(tmp_path / "hf", "testorg/tiny")
    r = _dynamo(["import", "lerobot", "testorg/tiny", "--out", str(tmp_path / "a"), "--no-progress"], tmp_path / "hf")
    assert r.returncode == 0, r.stderr
    store = EpisodeStore(tmp_path / "a")
    assert store.n_episodes == 2 and list(store.episode_lengths) == [6, 5]
    np.testing.assert_array_equal(store.episode(1)["action"], eps[1]["action"])
    assert store.attrs["hub_repo_id"] == "testorg/tiny" and store.attrs["hub_revision"] == COMMIT
    assert Path(store.attrs["source"]) == snap.resolve()
    # --revision: a commit of the cache (a branch or tag works the same through refs/)
    r = _dynamo(["import", "lerobot", "testorg/tiny", "--revision", COMMIT, "--out", str(tmp_path / "b"),
                 "--no-progress"], tmp_path / "hf")
    assert r.returncode == 0, r.stderr
    assert EpisodeStore(tmp_path / "b").n_episodes == 2
    # not in the cache, offline: one line saying how to pass a local folder
    r = _dynamo(["import", "lerobot", "testorg/absent", "--out", str(tmp_path / "c"), "--no-progress"], tmp_path / "hf")
    err = r.stderr.strip()
    assert r.returncode == 2 and "\n" not in err and "Traceback" not in err, err
    assert "testorg/absent: no such local path, not in the Hugging Face cache" in err and "dynamo import lerobot DIR" in err
    assert not (tmp_path / "c").exists()


def test_revision_needs_a_repo_id(tmp_path, capsys):
    import fixtures_formats as F

    F.make_lerobot_v21(tmp_path / "local", lengths=(4,), image_dtype="image")
    assert main(["import", "lerobot", str(tmp_path / "local"), "--revision", "main", "--out", str(tmp_path / "o"),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--revision main" in err and "is a local path" in err


def test_a_missing_local_path_is_not_a_repo_id(tmp_path, monkeypatch, capsys):
    """``data/pusht`` beside a folder ``data`` (or ``./x/y``, ``~/x``, ``/x/y``) is a mistyped local path: one
    line, no Hub request; ``ORG/NAME`` whose ORG is no local folder is still a repo id."""
    from dynamo.data.formats import hub

    def no_hub(*a, **k):
        raise AssertionError("the Hub was asked")

    monkeypatch.setattr(hub, "hub_snapshot", no_hub)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    assert hub.is_repo_id("testorg/tiny") and not hub.is_repo_id("data/pusht")
    assert not any(hub.is_repo_id(s) for s in ("./data/pusht", "../org/name", "~/org/name", "/org/name"))
    assert main(["import", "lerobot", "data/pusht", "--out", "data/out", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "data/pusht: no such folder (data/ is a local folder" in err, err
    assert main(["import", "lerobot", "./missing", "--out", "out", "--no-progress"]) == 2
    assert "./missing: no such folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"] and not list((tmp_path / "data").iterdir())


def test_import_out_inside_the_hub_snapshot_is_refused(tmp_path):
    pytest.importorskip("huggingface_hub")
    pytest.importorskip("pyarrow")
    snap, _ = _hf_cache(tmp_path / "hf", "testorg/tiny")
    before = sorted(p.name for p in snap.iterdir())
    r = _dynamo(["import", "lerobot", "testorg/tiny", "--out", str(snap / "out"), "--no-progress"], tmp_path / "hf")
    err = r.stderr.strip()
    assert r.returncode == 2 and "\n" not in err and "is inside the input" in err, err
    assert sorted(p.name for p in snap.iterdir()) == before
