"""The one trainer: exact resume, DDP equality, the NaN guard, bad input, checkpoints never half-written."""

import hashlib
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from dynamo import DynamoError
from dynamo.config import make_config
from dynamo.train import Trainer, pretrain

TINY = dict(arch="small_cnn", arch_kwargs={"embed_dim": 16, "width": 8}, n_layer=1, n_head=2, n_embd=8,
            obs_context=3, z_dim=4, batch_size=8, log_every=1)


def cfg(**kw):
    return make_config("pusht", dict(TINY, **kw))


def _weights(run):
    return load_file(str(run / "encoder.safetensors"))


@pytest.mark.parametrize("segment_len", [None, 7])
def test_resume_equals_uninterrupted_run(toy_store, tmp_path, segment_len):
    c = cfg(steps=6, ckpt_every=3, fd_dropout=0.3, segment_len=segment_len)  # dropout: the RNG state must be restored too
    pretrain(c, toy_store.path, tmp_path / "full", progress=False)

    t = Trainer(c, toy_store.path, tmp_path / "cut", progress=False)
    orig = t.objective.on_step

    def killed(step, total):
        orig(step, total)
        if step == 4:
            raise KeyboardInterrupt  # killed after a checkpoint at step 3
    t.objective.on_step = killed
    with pytest.raises(KeyboardInterrupt):
        t.fit()
    assert json.loads((tmp_path / "cut" / "ckpt" / "LATEST").read_text())["step"] == 3
    with pytest.raises(DynamoError, match="--resume"):
        pretrain(c, toy_store.path, tmp_path / "cut", progress=False)
    pretrain(c, toy_store.path, tmp_path / "cut", resume=True, progress=False)
    a, b = _weights(tmp_path / "full"), _weights(tmp_path / "cut")
    assert a.keys() == b.keys()
    if segment_len:   # 8 windows a step = 2 segments of 7 frames (5 windows each), each frame encoded once
        assert t.windows.segments_per_step == 2 and t.windows.segment == 7
    for k in a:
        assert torch.equal(a[k], b[k]), k


def _nan_loss_at_call(trainer, n: int) -> None:
    """Make the objective's n-th forward call return a NaN loss."""
    real_forward = trainer.objective.forward
    calls = {"n": 0}

    def forward(batch):
        calls["n"] += 1
        out = real_forward(batch)
        if calls["n"] == n:
            out["loss"] = out["loss"] * float("nan")
        return out
    trainer.objective.forward = forward
    trainer.model = trainer.objective


def test_nan_loss_stops_with_a_clear_error_and_keeps_the_checkpoint(toy_store, tmp_path):
    t = Trainer(cfg(steps=5, ckpt_every=2), toy_store.path, tmp_path / "run", progress=False)
    _nan_loss_at_call(t, 3)
    with pytest.raises(DynamoError, match=r"loss is nan at step 2.*step-0000002.*untouched"):
        t.fit()
    ck = tmp_path / "run" / "ckpt" / "step-0000002" / "model.safetensors"
    before = hashlib.sha256(ck.read_bytes()).hexdigest()
    assert load_file(str(ck))  # whole and readable
    assert not list((tmp_path / "run" / "ckpt").glob(".*tmp"))
    assert hashlib.sha256(ck.read_bytes()).hexdigest() == before


class _StandInEvent:
    """torch.cuda.Event for the lazy (CUDA) path of the non-finite check, run on the CPU."""
    def record(self):
        pass

    def synchronize(self):
        pass


def _nan_grad_at_call(trainer, n: int) -> None:
    """The n-th forward's loss stays finite, its gradient is NaN: 0 * sqrt(0 * sum(w)) is 0, and its derivative
    0 * (1 / (2 sqrt(0))) * 0 is NaN, as a finite loss can give where a norm or a square root meets zero."""
    real_forward = trainer.objective.forward
    calls = {"n": 0}
    w = next(p for p in trainer.objective.parameters() if p.requires_grad)

    def forward(batch):
        calls["n"] += 1
        out = real_forward(batch)
        if calls["n"] == n:
            out["loss"] = out["loss"] + 0.0 * torch.sqrt(0.0 * w.sum())
        return out
    trainer.objective.forward = forward
    trainer.model = trainer.objective


@pytest.mark.parametrize("lazy", [False, True])
def test_nan_gradient_with_a_finite_loss_stops_before_the_update(toy_store, tmp_path, monkeypatch, lazy):
    """A finite loss with a NaN gradient (what a CI run once showed as "loss is nan at step 1": the update of
    step 0 had made every weight NaN) stops at its own step, naming the gradient; on the CPU before the update,
    so the weights stay finite; on the CUDA path (lazy, stand-in event) before the next checkpoint."""
    monkeypatch.setattr(torch.cuda, "Event", _StandInEvent)
    t = Trainer(cfg(steps=6, ckpt_every=2), toy_store.path, tmp_path / "run", progress=False)
    t.guard.lazy = lazy
    _nan_grad_at_call(t, 4)
    with pytest.raises(DynamoError, match=r"gradient norm is nan at step 3.*step-0000002.*untouched"):
        t.fit()
    assert json.loads((tmp_path / "run" / "ckpt" / "LATEST").read_text())["step"] == 2
    finite = all(torch.isfinite(p).all() for p in t.objective.parameters())
    assert finite != lazy   # the CPU check comes before the update; the lazy one a step later, before any checkpoint


def test_bf16_auto_on_the_cpu_only_from_64_px(toy_store, tmp_path, monkeypatch):
    """bf16=auto on a CPU that has bf16 stays float32 below 64 px (at 16 px step 0's gradient was inf in 4 of 10
    bf16 runs), and is bf16 from 64 px; bf16=on is always on."""
    import dynamo.train as train_mod
    monkeypatch.setattr(train_mod, "bf16_supported", lambda device: True)
    assert min(toy_store.image_shape) < 64
    assert not Trainer(cfg(steps=1), toy_store.path, tmp_path / "a", progress=False).use_bf16
    assert Trainer(cfg(steps=1, bf16="on"), toy_store.path, tmp_path / "b", progress=False).use_bf16
    from dynamo.data.store import EpisodeStore
    monkeypatch.setattr(EpisodeStore, "image_shape", property(lambda self: (64, 64)))
    assert Trainer(cfg(steps=1), toy_store.path, tmp_path / "c", progress=False).use_bf16


def test_bad_inputs(toy_store, tmp_path):
    with pytest.raises(DynamoError, match="fewer than obs_context"):
        Trainer(cfg(obs_context=200, steps=1), toy_store.path, tmp_path / "r", progress=False)
    with pytest.raises(DynamoError, match="no such dataset"):
        Trainer(cfg(steps=1), tmp_path / "nope", tmp_path / "r", progress=False)
    with pytest.raises(DynamoError, match="obs_context must be >= 2"):
        cfg(obs_context=1)
    bad = tmp_path / "w.pth"
    bad.write_bytes(b"not a checkpoint")
    from dynamo.encoders import load_encoder
    with pytest.raises(DynamoError, match="w.pth: cannot read weights"):
        load_encoder(f"imagenet:{bad}")
    with pytest.raises(DynamoError, match="weights file not found"):
        load_encoder(f"imagenet:{tmp_path / 'missing.pth'}")


def test_imagenet_init_from_torchvision_state_dict(toy_store, tmp_path):
    import torchvision

    from dynamo.encoders import load_encoder
    torch.manual_seed(1)
    ref = torchvision.models.resnet18(weights=None)
    torch.save(ref.state_dict(), tmp_path / "resnet18-imagenet.pth")
    enc = load_encoder(f"imagenet:{tmp_path / 'resnet18-imagenet.pth'}")
    x = torch.randint(0, 255, (2, 3, 32, 32), dtype=torch.uint8)
    ref.fc = torch.nn.Identity()
    ref.eval()
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1) * 255
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1) * 255
    with torch.no_grad():
        assert torch.allclose(enc(x), ref((x.float() - mean) / std), atol=1e-5)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_ddp_two_processes_match_one(toy_store, tmp_path):
    """torchrun with 2 CPU processes (gloo): replicas stay identical and match 1 process with the same global
    batch. The covariance term is a statistic of each process's local minibatch, so it is switched off here
    (cov_coef=0) to make the two set-ups the same computation; the small CNN uses GroupNorm (no batch stats)."""
    common = ["--data", str(toy_store.path), "--preset", "pusht", "--steps", "3", "--batch-size", "8",
              "--no-progress", "--json", "--arch", "small_cnn"]
    sets = []
    for k, v in dict(TINY, cov_coef=0.0, bf16="off").items():
        if k in ("batch_size", "arch"):
            continue
        sets += ["--set", f"{k}={json.dumps(v)}"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    one = subprocess.run([sys.executable, "-m", "dynamo", "pretrain", *common, *sets, "--out", str(tmp_path / "one")],
                         capture_output=True, text=True, env=env, timeout=300)
    assert one.returncode == 0, one.stderr[-2000:]
    two = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2",
                          f"--master_port={_free_port()}", "-m", "dynamo", "pretrain", *common, *sets,
                          "--out", str(tmp_path / "two")], capture_output=True, text=True, env=env, timeout=300)
    assert two.returncode == 0, two.stderr[-3000:]
    last = json.loads([line for line in two.stdout.splitlines() if line.startswith("{")][-1])
    assert last["replica_max_diff"] == 0.0
    a, b = _weights(tmp_path / "one"), _weights(tmp_path / "two")
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5, rtol=1e-4), k


def test_collapse_guard_warns_when_directions_collapse(toy_store, tmp_path):
    logs = []
    t = Trainer(cfg(steps=3), toy_store.path, tmp_path / "run", progress=False, log=logs.append)
    real_forward = t.objective.forward

    def collapsed(batch):  # the real loss, reported with the statistics of a collapsed embedding
        out = real_forward(batch)
        out["embed_dir_std"] = torch.tensor(0.01)
        return out
    t.objective.forward = collapsed
    t.model = t.objective
    t.fit()
    assert any("representation collapse?" in m and "0.010" in m for m in logs)
    logs.clear()
    Trainer(cfg(steps=2), toy_store.path, tmp_path / "ok", progress=False, log=logs.append).fit()
    assert not any("collapse" in m for m in logs)


# ---- issue 12: time limit, device frames, channels_last, compile -------------------------------------------
@pytest.mark.parametrize("channels_last", [False, True])
def test_time_limit_stops_resumably_and_resume_equals_uninterrupted(toy_store, tmp_path, channels_last):
    """channels_last: the loaded AdamW moments take the weights' memory format (the fused step pairs elements by
    memory position; with contiguous moments a resumed run diverged at its first step)."""
    kw = dict(channels_last=True, arch_kwargs={"embed_dim": 16, "width": 8, "norm": "batch"}) if channels_last else {}
    c = cfg(steps=6, ckpt_every=4, fd_dropout=0.3, segment_len=7, **kw)
    pretrain(c, toy_store.path, tmp_path / "full", progress=False)
    logs = []
    for n in (1, 2):   # a limit of 0 s stops after the step in progress: twice, then a resume without a limit
        last = pretrain(c, toy_store.path, tmp_path / "cut", resume=n > 1, progress=False, max_seconds=0,
                        log=logs.append)
        assert not last["finished"] and last["step"] == n and last["total_steps"] == 6
        assert logs[-1] == f"stopped at step {n}/6 by the time limit; rerun with --resume to finish"
        assert json.loads((tmp_path / "cut" / "ckpt" / "LATEST").read_text())["step"] == n
        assert not (tmp_path / "cut" / "encoder.safetensors").exists()       # unfinished: no encoder
        assert not list((tmp_path / "cut" / "ckpt").glob(".*tmp"))           # whole checkpoints only
    last = pretrain(c, toy_store.path, tmp_path / "cut", resume=True, progress=False, log=logs.append)
    assert last["finished"] and last["step"] == 6 and last["epochs_done"] == 6 / last["steps_per_epoch"]
    a, b = _weights(tmp_path / "full"), _weights(tmp_path / "cut")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    with pytest.raises(DynamoError, match="time limit must be >= 0"):
        Trainer(c, toy_store.path, tmp_path / "x", progress=False, max_seconds=-1)


def test_cli_time_limit_exit_0_and_resume(toy_store, tmp_path, capsys):
    from dynamo.cli import main

    args = ["pretrain", "--data", str(toy_store.path), "--preset", "pusht", "--steps", "3", "--arch", "small_cnn",
            "--out", str(tmp_path / "r"), "--no-progress", "--set", 'arch_kwargs={"embed_dim": 16, "width": 8}',
            "--set", "n_layer=1", "--set", "n_head=2", "--set", "n_embd=8", "--set", "batch_size=8"]
    assert main(args + ["--time-limit", "0", "--json"]) == 0
    out = capsys.readouterr().out
    assert "stopped at step 1/3 by the time limit; rerun with --resume to finish" in out
    assert "encoder written" not in out and json.loads(out.splitlines()[-1])["finished"] is False
    assert main(args + ["--resume"]) == 0
    assert "encoder written" in capsys.readouterr().out and (tmp_path / "r" / "encoder.safetensors").is_file()
    assert main(args + ["--estimate", "1", "--json"]) == 0
    est = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert est["total_steps"] == 3 and est["done_steps"] == 3 and est["remaining_seconds"] == 0
    assert est["images_per_s"] > 0
    assert main(args + ["--time-limit", "-1"]) == 2
    assert "error: --time-limit=-1.0 is out of range; --time-limit takes a number >= 0" in capsys.readouterr().err


@pytest.mark.parametrize("segment", [None, 7])
def test_device_frames_gather_equals_numpy(toy_store, segment):
    """Frames held as one torch tensor (forced on the CPU) give the numpy loader's batches exactly."""
    from dynamo.data.windows import WindowBatches

    eps = np.arange(toy_store.n_episodes)
    ram = WindowBatches(toy_store, eps, 3, 8, seed=0, segment=segment)
    lazy = WindowBatches(toy_store, eps, 3, 8, seed=0, segment=segment, cache_bytes=0)
    dev = WindowBatches(toy_store, eps, 3, 8, seed=0, segment=segment, device="cpu", device_frames=float("inf"))
    assert dev.on_device and torch.is_tensor(dev.frames) and not ram.on_device and isinstance(ram.frames, np.ndarray)
    assert not WindowBatches(toy_store, eps, 3, 8, seed=0, device="cpu").on_device   # CPU default: numpy
    for step in (0, 1, ram.steps_per_epoch + 2):
        a, b, c = ram.load(ram.batch(step)), dev.load(dev.batch(step)), lazy.load(lazy.batch(step))
        assert a.keys() == b.keys() == c.keys() and ("valid" in a) == bool(segment)
        for k in a:
            assert a[k].dtype == b[k].dtype and a[k].stride() == b[k].stride(), k
            assert torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]), k


def test_device_frames_training_equals_numpy(toy_store, tmp_path):
    c = cfg(steps=3, segment_len=7)
    pretrain(c, toy_store.path, tmp_path / "np", progress=False)
    last = pretrain(c, toy_store.path, tmp_path / "dev", progress=False, device_frames=float("inf"))
    assert last["frames_on_device"]
    a, b = _weights(tmp_path / "np"), _weights(tmp_path / "dev")
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_channels_last_weights_and_inputs(toy_store, tmp_path):
    from dynamo.train import channels_last_frames

    x = torch.randint(0, 255, (2, 3, 1, 3, 8, 8), dtype=torch.uint8)     # NCHW strides
    y = channels_last_frames(x)
    assert torch.equal(x, y) and y.flatten(0, 2).is_contiguous(memory_format=torch.channels_last)
    assert channels_last_frames(y) is y
    t = Trainer(cfg(steps=1, channels_last=True, arch_kwargs={"embed_dim": 16, "width": 8, "norm": "batch"}),
                toy_store.path, tmp_path / "run", progress=False)
    conv = t.objective.encoder.net[0]
    seen = []
    conv.register_forward_pre_hook(lambda m, inp: seen.append(inp[0].is_contiguous(memory_format=torch.channels_last)))
    t.fit()
    assert conv.weight.is_contiguous(memory_format=torch.channels_last) and seen == [True]


def test_compile_keeps_names_and_results(toy_store, tmp_path, monkeypatch):
    """compile=True compiles the encoder in place (parameter names unchanged); with the eager backend (no C
    compiler on the test machine's clock) the weights equal an uncompiled run's."""
    calls = []
    real = torch.compile

    def eager(*a, **kw):
        calls.append(a)
        return real(*a, **dict(kw, backend="eager"))
    monkeypatch.setattr(torch, "compile", eager)
    pretrain(cfg(steps=2), toy_store.path, tmp_path / "plain", progress=False)
    assert not calls
    pretrain(cfg(steps=2, compile=True), toy_store.path, tmp_path / "comp", progress=False)
    assert len(calls) == 1
    a, b = _weights(tmp_path / "plain"), _weights(tmp_path / "comp")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-6), k


@pytest.mark.parametrize("lazy", [False, True])
def test_nan_guard_lazy_path_reports_the_step(toy_store, tmp_path, monkeypatch, lazy):
    """The CUDA path of the non-finite check (read one step late, and before every checkpoint), run on the CPU
    with a stand-in CUDA event: same error, same untouched checkpoint."""
    monkeypatch.setattr(torch.cuda, "Event", _StandInEvent)
    t = Trainer(cfg(steps=6, ckpt_every=2), toy_store.path, tmp_path / "run", progress=False)
    t.guard.lazy = lazy
    _nan_loss_at_call(t, 4)   # step 3: with the lazy check, found at step 4 (before the checkpoint of step 4)
    with pytest.raises(DynamoError, match=r"loss is nan at step 3.*step-0000002.*untouched"):
        t.fit()
    assert json.loads((tmp_path / "run" / "ckpt" / "LATEST").read_text())["step"] == 2
