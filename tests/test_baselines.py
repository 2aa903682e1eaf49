"""Baseline objectives (BYOL, BYOL-T, MoCo-v3, TCN-SV/MV, MAE, RPT, ground-truth-action variants) through the
one shared trainer, plus their pieces (augmentations, LARS, ViT).

Each objective is trained a few steps on a tiny toy-world store (32 px) by ``dynamo.train.Trainer.fit`` — the
loop ``dynamo.train.pretrain`` runs — and its loss on one fixed batch (same random draws) must go down.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from dynamo import DynamoError
from dynamo.config import make_config
from dynamo.data.writer import write_store
from dynamo.envs.toy import expert_episode
from dynamo.train import Trainer


SMALL_CNN = dict(arch="small_cnn", arch_kwargs={"embed_dim": 32, "width": 16})
TINY_VIT = dict(arch="vit_tiny", arch_kwargs={"img_size": 32, "patch_size": 8, "embed_dim": 64, "depth": 2,
                                              "num_heads": 2})
SMALL_T = dict(n_layer=1, n_head=2, n_embd=32)


def _episode(seed, size=32, views=1):
    e = expert_episode(seed, image_size=size)
    frames = e["frames"]
    if views > 1:  # a second "camera": the same scene mirrored and tinted, so views differ but agree in time
        second = frames[:, :, :, ::-1].copy()
        second[..., 2] = 255 - second[..., 2]
        frames = np.concatenate([frames, second], axis=1)
    return {"frames": frames, "state": e["state"], "action": e["action"]}


@pytest.fixture(scope="module")
def toy_store(tmp_path_factory):
    return write_store(tmp_path_factory.mktemp("toy") / "toy32", [_episode(s) for s in range(5)]).path


@pytest.fixture(scope="module")
def toy_store_2view(tmp_path_factory):
    path = tmp_path_factory.mktemp("toy2") / "toy32x2"
    return write_store(path, [_episode(s, views=2) for s in range(4)], view_names=["img", "img_1"]).path


@pytest.fixture(scope="module")
def colour_store(tmp_path_factory):
    """Frames whose red and green levels move by 40 * a_t: the action is visible in (o_t, o_{t+1})."""
    rng = np.random.default_rng(0)
    eps = []
    for _ in range(4):
        T = 24
        a = rng.uniform(-1, 1, (T, 2)).astype(np.float32)
        level = np.zeros((T, 2))
        level[0] = rng.uniform(80, 170, 2)
        for t in range(T - 1):
            level[t + 1] = np.clip(level[t] + 40 * a[t], 0, 255)
            a[t] = (level[t + 1] - level[t]) / 40                       # the action that was executed
        # stripes [level | 0 | 255]: contrast that the small CNN's GroupNorm keeps (it removes offset and scale)
        frames = np.zeros((T, 1, 16, 16, 3), np.uint8)
        frames[:, :, :, 11:] = 255
        frames[:, :, :, :6, 0] = level[:, 0, None, None, None]
        frames[:, :, :, :6, 1] = level[:, 1, None, None, None]
        eps.append({"frames": frames, "action": a})
    return write_store(tmp_path_factory.mktemp("colour") / "c16", eps).path


def _fixed_loss(objective, batch, seed=123) -> float:
    torch.manual_seed(seed)
    with torch.no_grad():
        return float(objective(batch)["loss"])


def train_and_compare(store, tmp_path, method, steps=12, **overrides):
    cfg = make_config("pusht", dict(method=method, batch_size=8, steps=steps, warmup_epochs=0, log_every=1,
                                  val_fraction=0.2, bf16="off", ckpt_every=10_000, seed=0,
                                  **{**SMALL_T, **SMALL_CNN, **overrides}))
    tr = Trainer(cfg, store, tmp_path / f"run_{method}", device="cpu", progress=False, log=lambda *a: None)
    batch = tr.windows.load(tr.windows.batch(0))
    before = _fixed_loss(tr.objective, batch)
    tr.fit()
    after = _fixed_loss(tr.objective, batch)
    log = [json.loads(l) for l in (tmp_path / f"run_{method}" / "log.jsonl").read_text().splitlines()]
    assert len(log) == steps and all(math.isfinite(r["loss"]) for r in log)
    assert all("embed_std" in r and r["embed_std"] > 1e-4 for r in log)
    assert all(math.isfinite(r["grad_norm"]) and r["grad_norm"] > 0 for r in log)    # logged with or without clipping
    assert (tmp_path / f"run_{method}" / "encoder.safetensors").is_file()
    return before, after, tr


ADAM = dict(optimizer="adamw", lr=3e-3, grad_clip=0.0)


@pytest.mark.parametrize("method,overrides", [
    ("byol", dict(ADAM, ema_beta=0.9, method_kwargs={"proj_hidden": 64, "proj_dim": 32})),
    ("byol_t", dict(ADAM, ema_beta=0.9, method_kwargs={"proj_hidden": 64, "proj_dim": 32})),
    ("moco", dict(ADAM, steps=40, ema_beta=0.9, method_kwargs={"mlp_dim": 64, "dim": 32, "temperature": 0.2})),
    ("tcn_sv", dict(ADAM, method_kwargs={"window": 6, "neg_gap": 3, "loss": "npairs"})),
    ("tcn_sv", dict(ADAM, method_kwargs={"window": 6, "neg_gap": 3})),
    ("rpt", dict(ADAM, obs_context=4, ema_beta=0.9)),
    ("mae", dict(ADAM, **TINY_VIT, method_kwargs={"decoder_dim": 32, "decoder_depth": 1, "decoder_heads": 2})),
    ("dynamo_gt", dict(ADAM, obs_context=3, z_dim=4, method_kwargs={"head_hidden": 32})),
])
def test_objective_loss_decreases(toy_store, tmp_path, method, overrides):
    overrides = dict(overrides)
    before, after, tr = train_and_compare(toy_store, tmp_path, method, **overrides)
    assert after < before, f"{method}: loss on a fixed batch went {before:.4f} -> {after:.4f}"


@pytest.mark.parametrize("method", ["inverse_gt", "dynamo_gt"])
def test_ground_truth_action_variants_train(colour_store, tmp_path, method):
    before, after, _ = train_and_compare(colour_store, tmp_path, method, steps=12, obs_context=3, z_dim=4,
                                         method_kwargs={} if method == "inverse_gt" else {"head_hidden": 32}, **ADAM)
    assert after < before


class _LevelEncoder(torch.nn.Module):
    """A fixed 'perfect' encoder for the colour store: s = (red, green) level of the left stripe, in [0, 1]."""

    embed_dim = 2

    def forward(self, x):
        return x[:, :2, :, :6].float().mean(dim=(2, 3)) / 255.0


@pytest.mark.parametrize("method", ["inverse_gt", "dynamo_gt"])
def test_ground_truth_actions_are_aligned_with_transitions(colour_store, method):
    """With an encoder that sees the colour levels, the action term goes to ~0: a_t is predicted from a position
    that has seen o_t and o_{t+1} (a target from a later transition would be unpredictable: the a_t are
    independent draws)."""
    from dynamo.data.store import EpisodeStore
    from dynamo.data.windows import WindowBatches
    from dynamo.ssl import build_objective

    cfg = make_config("pusht", dict(method=method, obs_context=3, z_dim=4, n_layer=1, n_head=2, n_embd=64,
                                  cov_coef=0.0, arch="small_cnn", arch_kwargs={"embed_dim": 2, "width": 8}))
    store = EpisodeStore(colour_store)
    torch.manual_seed(0)
    obj = build_objective(cfg, n_views=1, action_dim=2)
    obj.encoder = _LevelEncoder()
    if getattr(obj, "target_encoder", None) is not None:
        obj.target_encoder = _LevelEncoder()
    windows = WindowBatches(store, np.arange(store.n_episodes), 3, 32, seed=0)
    opt = torch.optim.Adam([p for p in obj.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for step in range(240):
        out = obj(windows.load(windows.batch(step)))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["action"]))
    assert np.mean(losses[:5]) > 0.8 and np.mean(losses[-20:]) < 0.25, (losses[:5], losses[-10:])


def test_tcn_multiview_on_two_view_store(toy_store_2view, tmp_path):
    before, after, tr = train_and_compare(toy_store_2view, tmp_path, "tcn_mv",
                                          **dict(ADAM, method_kwargs={"window": 5, "neg_gap": 3}))
    assert tr.objective.multi_view and tr.store.n_views == 2
    assert after < before


def test_tcn_mv_needs_two_views(toy_store, tmp_path):
    cfg = make_config("pusht", dict(method="tcn_mv", **SMALL_CNN, batch_size=8, steps=1))
    with pytest.raises(DynamoError, match="two or more"):
        Trainer(cfg, toy_store, tmp_path / "r", device="cpu", progress=False)


class _Stop(Exception):
    pass


def test_byol_with_lars_moves_and_resumes(toy_store, tmp_path, monkeypatch):
    """The paper's recipe (LARS, lr scaled by batch/256) runs in the shared loop and resumes exactly."""
    common = dict(method="byol", optimizer="lars", lr=0.2, weight_decay=1.5e-6, grad_clip=0.0, batch_size=8,
                  warmup_epochs=0, bf16="off", val_fraction=0.2, log_every=1, ckpt_every=3,
                  method_kwargs={"proj_hidden": 64, "proj_dim": 32}, **SMALL_CNN)
    from dynamo.ssl.lars import LARS

    full = Trainer(make_config("pusht", dict(common, steps=6)), toy_store, tmp_path / "a", device="cpu", progress=False)
    assert isinstance(full.opt, LARS) and full.opt.param_groups[0]["lr_scale"] == pytest.approx(8 / 256)
    w0 = full.objective.encoder.state_dict()["net.0.weight"].clone()
    full.fit()
    assert not torch.equal(w0, full.objective.encoder.state_dict()["net.0.weight"])
    import dynamo.train as train_mod

    save = train_mod.save_checkpoint

    def save_then_stop(run, step, *a, **k):  # a run killed right after its step-3 checkpoint
        out = save(run, step, *a, **k)
        if step == 3:
            raise _Stop
        return out

    monkeypatch.setattr(train_mod, "save_checkpoint", save_then_stop)
    part = Trainer(make_config("pusht", dict(common, steps=6)), toy_store, tmp_path / "b", device="cpu", progress=False)
    with pytest.raises(_Stop):
        part.fit()
    monkeypatch.setattr(train_mod, "save_checkpoint", save)
    rest = Trainer(make_config("pusht", dict(common, steps=6)), toy_store, tmp_path / "b", device="cpu", progress=False)
    rest.fit(resume=True)
    for k, v in full.objective.state_dict().items():
        torch.testing.assert_close(rest.objective.state_dict()[k], v, msg=k)


def test_ground_truth_variants_need_actions(tmp_path):
    eps = [{k: v for k, v in _episode(s).items() if k != "action"} for s in range(3)]
    store = write_store(tmp_path / "noact", eps).path
    for method in ("inverse_gt", "dynamo_gt"):
        cfg = make_config("pusht", dict(method=method, **SMALL_CNN, **SMALL_T, batch_size=4, steps=1, obs_context=3))
        with pytest.raises(DynamoError, match="no actions"):
            Trainer(cfg, store, tmp_path / method, device="cpu", progress=False)


def test_unknown_method_option_is_an_error(toy_store, tmp_path):
    cfg = make_config("pusht", dict(method="byol", **SMALL_CNN, batch_size=8, steps=1, method_kwargs={"nope": 1}))
    with pytest.raises(DynamoError, match="nope"):
        Trainer(cfg, toy_store, tmp_path / "r", device="cpu", progress=False)


def test_defaults_follow_table_14():
    from dynamo.ssl import byol, mae, moco

    assert (moco.DEFAULTS["optimizer"], moco.DEFAULTS["batch_size"], moco.DEFAULTS["lr"], moco.DEFAULTS["weight_decay"],
            moco.DEFAULTS["epochs"]) == ("lars", 1024, 0.6, 1e-6, 200)
    assert (byol.DEFAULTS["optimizer"], byol.DEFAULTS["batch_size"], byol.DEFAULTS["lr"], byol.DEFAULTS["weight_decay"],
            byol.DEFAULTS["epochs"]) == ("lars", 512, 0.2, 1.5e-6, 200)
    assert (mae.DEFAULTS["optimizer"], mae.DEFAULTS["batch_size"], mae.DEFAULTS["lr"], mae.DEFAULTS["weight_decay"],
            mae.DEFAULTS["epochs"]) == ("adamw", 64, 2.5e-5, 0.05, 400)
    for mod in (byol, mae, moco):
        make_config("pusht", dict(mod.DEFAULTS, method=mod.__name__.rsplit(".", 1)[1]))  # valid PretrainConfig overrides


def test_mae_run_folder_reloads_as_vit(toy_store, tmp_path):
    from dynamo.encoders import load_encoder

    _, _, tr = train_and_compare(toy_store, tmp_path, "mae", steps=2, **dict(ADAM, **TINY_VIT))
    enc = load_encoder(tmp_path / "run_mae")
    x = torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8)
    torch.testing.assert_close(enc(x), tr.objective.encoder.eval()(x))


# ---- pieces ------------------------------------------------------------------------------------------------
def test_lars_trust_ratio_and_exclusions():
    from dynamo.ssl.lars import LARS

    w = torch.nn.Parameter(torch.full((2, 2), 2.0))
    b = torch.nn.Parameter(torch.ones(2))
    opt = LARS([w, b], lr=0.5, weight_decay=0.1, momentum=0.9, trust_coefficient=0.01)
    w.grad, b.grad = torch.ones(2, 2), torch.ones(2)
    opt.step()
    u = torch.ones(2, 2) + 0.1 * 2.0
    eta = 0.01 * torch.linalg.vector_norm(torch.full((2, 2), 2.0)) / torch.linalg.vector_norm(u)
    torch.testing.assert_close(w.detach(), torch.full((2, 2), 2.0) - 0.5 * eta * u)
    torch.testing.assert_close(b.detach(), torch.ones(2) - 0.5)          # plain SGD for 1-d params
    opt.step()                                                            # momentum accumulates
    torch.testing.assert_close(b.detach(), torch.ones(2) - 0.5 - 0.5 * 1.9)


def test_augment_ops_match_torchvision():
    from torchvision.transforms.v2 import functional as TF

    from dynamo.ssl import augment as A

    torch.manual_seed(0)
    x = torch.rand(3, 3, 16, 16)
    f = torch.tensor([0.6, 1.0, 1.4])
    for ours, theirs in [(A.adjust_brightness, TF.adjust_brightness), (A.adjust_contrast, TF.adjust_contrast),
                         (A.adjust_saturation, TF.adjust_saturation)]:
        got = ours(x, f)
        for i in range(3):
            torch.testing.assert_close(got[i], theirs(x[i], float(f[i])), atol=1e-5, rtol=0)
    h = torch.tensor([-0.3, 0.05, 0.45])
    got = A.adjust_hue(x, h)
    for i in range(3):
        torch.testing.assert_close(got[i], TF.adjust_hue(x[i], float(h[i])), atol=1e-4, rtol=0)
    torch.testing.assert_close(A.grayscale(x)[0], TF.rgb_to_grayscale(x[0]), atol=1e-5, rtol=0)
    sol = A.solarize(x, torch.tensor([True, False, True]))
    torch.testing.assert_close(sol[0], TF.solarize(x[0], 0.5))
    torch.testing.assert_close(sol[1], x[1])
    # a whole-image box is the identity; a flipped whole-image box is the horizontal flip
    whole = torch.tensor([[0.5, 0.5, 1.0, 1.0]] * 3)
    torch.testing.assert_close(A.crop_resize(x, whole), x, atol=1e-5, rtol=0)
    torch.testing.assert_close(A.crop_resize(x, whole, flip=torch.tensor([True, False, True]))[0], TF.horizontal_flip(x[0]),
                               atol=1e-5, rtol=0)
    # a blur with a tiny sigma leaves the image as it is
    torch.testing.assert_close(A.gaussian_blur(x, torch.full((3,), 1e-3), 5), x, atol=1e-5, rtol=0)


def test_augment_draws_per_image_parameters():
    from dynamo.ssl.augment import Augment, AugConfig

    torch.manual_seed(0)
    img = torch.randint(0, 256, (1, 3, 24, 24), dtype=torch.uint8).expand(6, -1, -1, -1)
    out = Augment(AugConfig(solarize_p=0.5))(img)
    assert out.shape == (6, 3, 24, 24) and out.dtype == torch.float32
    assert 0 <= float(out.min()) and float(out.max()) <= 255
    flat = out.flatten(1)
    assert all(not torch.allclose(flat[0], flat[i]) for i in range(1, 6))   # same input, different views
    boxes = __import__("dynamo.ssl.augment", fromlist=["x"]).resized_crop_boxes(4000, (0.08, 1.0), (3 / 4, 4 / 3))
    area = boxes[:, 2] * boxes[:, 3]
    assert 0.07 < float(area.min()) and float(area.max()) <= 1.0 + 1e-6
    assert bool(((boxes[:, 0] - boxes[:, 2] / 2) >= -1e-6).all() & ((boxes[:, 0] + boxes[:, 2] / 2) <= 1 + 1e-6).all())


def test_vit_patch_grid_and_sincos():
    from dynamo.encoders import build_encoder
    from dynamo.encoders.vit import sincos_pos_embed_2d

    enc = build_encoder("vit_tiny", img_size=32, patch_size=8, embed_dim=32, depth=1, num_heads=2)
    assert enc.pos_embed.shape == (1, 17, 32) and not enc.pos_embed.requires_grad
    x = torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8)
    assert enc(x).shape == (2, 32)
    assert enc(torch.randint(0, 256, (2, 3, 48, 48), dtype=torch.uint8)).shape == (2, 32)   # 6x6 grid: interpolated
    t = sincos_pos_embed_2d(8, 2)
    assert torch.equal(t[0], torch.zeros(8)) and t.shape == (5, 8)
    torch.testing.assert_close(t[1, :2], torch.tensor([0.0, 0.0]))   # sin(0) of the x half


def _indexed_frames(B=16, T=8, V=2, size=8):
    """frames whose pixel values encode (time, view): o[b, t, v] = 10 t + v + 1 everywhere."""
    t = torch.arange(T).view(1, T, 1, 1, 1, 1)
    v = torch.arange(V).view(1, 1, V, 1, 1, 1)
    return (10 * t + v + 1).expand(B, T, V, 3, size, size).to(torch.uint8).contiguous()


def test_tcn_samples_near_positives_and_far_negatives():
    from dynamo.ssl.tcn import TCN, TCNOptions

    torch.manual_seed(0)
    o = _indexed_frames()
    cfg = make_config("pusht", dict(method="tcn_sv", **SMALL_CNN))
    sv = TCN(cfg, multi_view=False, n_views=2, opts=TCNOptions(window=8, pos_radius=1, neg_gap=4))
    mv = TCN(cfg, multi_view=True, n_views=2, opts=TCNOptions(window=8, neg_gap=4))
    for _ in range(20):
        a, p, n = (x[:, 0, 0, 0].long() - 1 for x in sv.sample(o))        # 10 t + v
        ta, tp, tn = a // 10, p // 10, n // 10
        assert ((ta - tp).abs() == 1).all() and ((ta - tn).abs() >= 4).all()
        assert torch.equal(a % 10, p % 10) and torch.equal(a % 10, n % 10)   # single view: one camera
        a, p, n = (x[:, 0, 0, 0].long() - 1 for x in mv.sample(o))
        assert torch.equal(a // 10, p // 10) and bool((a % 10 != p % 10).all())   # same instant, other camera
        assert torch.equal(a % 10, n % 10)                                       # negative: anchor's camera
        assert ((a // 10 - n // 10).abs() >= 4).all()


def test_byol_t_pairs_adjacent_frames():
    from dynamo.ssl.byol import BYOL, BYOLOptions

    o = _indexed_frames(B=64, T=2, V=1)
    cfg = make_config("pusht", dict(method="byol_t", **SMALL_CNN))
    x1, x2 = BYOL(cfg, temporal=True, opts=BYOLOptions(proj_hidden=8, proj_dim=4, temporal_prob=0.5)).pairs(o)
    t1, t2 = x1[:, 0, 0, 0] // 10, x2[:, 0, 0, 0] // 10
    assert (t1 == 0).all() and 10 < int((t2 == 1).sum()) < 54          # about half the pairs are (o_t, o_{t+1})
    x1, x2 = BYOL(make_config("pusht", dict(method="byol", **SMALL_CNN)), opts=BYOLOptions(proj_hidden=8, proj_dim=4)).pairs(o[:, :1])
    assert torch.equal(x1, x2)


def test_mae_masking_and_patch_order():
    from dynamo.ssl.mae import patchify, random_masking

    ids_keep, ids_restore, mask = random_masking(5, 16, 4, "cpu")
    assert (mask.sum(1) == 12).all()
    assert all(bool((mask[i, ids_keep[i]] == 0).all()) for i in range(5))
    x = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).view(2, 3, 8, 8)
    P = patchify(x, 4)                                                  # (2, 4, 48): row-major patches
    assert P.shape == (2, 4, 48)
    torch.testing.assert_close(P[0, 1].view(4, 4, 3).permute(2, 0, 1), x[0, :, :4, 4:])


def test_rpt_masks_at_least_one_and_keeps_one():
    from dynamo.ssl.rpt import RPT, RPTOptions

    cfg = make_config("pusht", dict(method="rpt", obs_context=2, **SMALL_CNN, **SMALL_T))
    for ratio in (0.0, 0.5, 1.0):
        M = RPT(cfg, RPTOptions(mask_ratio=ratio)).mask(50, 2, "cpu")
        assert (M.sum(1) == 1).all()
