"""Pretrained-weight loaders (R3M, VC-1, MVP): a randomly initialised file in each release's layout is mapped,
and the loaded encoder computes what the released model computes (references written here independently:
torchvision's ResNet for R3M, a functional timm-style ViT for VC-1 / MVP)."""

from __future__ import annotations

import argparse

import pytest
import torch
import torch.nn.functional as F
import torchvision

from dynamo import DynamoError
from dynamo.encoders import PRETRAINED_LOADERS, load_encoder

MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


def _images(n=2, size=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, generator=g)


# ---- R3M ----------------------------------------------------------------------------------------------------
def _r3m_file(tmp_path, depth):
    """A model.pt as R3M publishes it: {"r3m": state dict of the DataParallel-wrapped R3M module}."""
    torch.manual_seed(depth)
    convnet = getattr(torchvision.models, f"resnet{depth}")(weights=None)
    convnet.fc = torch.nn.Identity()
    with torch.no_grad():  # non-trivial BatchNorm statistics, so eval-mode outputs depend on them
        for m in convnet.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    sd = {f"module.convnet.{k}": v for k, v in convnet.state_dict().items()}
    sd["module.lang_enc.model.weight"] = torch.randn(4, 4)           # the language head R3M ships alongside
    sd["module.lang_rew.0.weight"] = torch.randn(4, 4)
    path = tmp_path / f"r3m_{depth}" / "model.pt"
    path.parent.mkdir()
    torch.save({"r3m": sd, "global_step": 10}, path)
    return path, convnet.eval()


@pytest.mark.parametrize("depth,dim", [(18, 512), (50, 2048)])
def test_r3m_loader_matches_reference(tmp_path, depth, dim):
    path, convnet = _r3m_file(tmp_path, depth)
    enc = load_encoder(f"r3m:{path}")
    assert enc.embed_dim == dim
    x = _images()
    with torch.no_grad():
        ref = convnet((x.float() / 255.0 - MEAN) / STD)                 # R3M: obs / 255, ImageNet normalisation
        torch.testing.assert_close(enc(x), ref, atol=1e-4, rtol=1e-4)
    assert enc.weights_hash.startswith("r3m-")


def test_r3m18_is_a_plain_resnet18_encoder(tmp_path):
    from dynamo.encoders import ResNet18Encoder
    from dynamo.encoders.pretrained import load_r3m

    path, _ = _r3m_file(tmp_path, 18)
    enc = load_r3m(path)
    assert isinstance(enc, ResNet18Encoder)          # so it can initialise arch resnet18 (fine-tuning)
    assert PRETRAINED_LOADERS["r3m"] is load_r3m


# ---- VC-1 / MVP: timm ViT layout ----------------------------------------------------------------------------
def _vit_state_dict(D=128, depth=2, patch=8, img=32, seed=0, with_decoder=True):
    g = torch.Generator().manual_seed(seed)

    def r(*shape, s=0.05):
        return torch.randn(*shape, generator=g) * s

    n = (img // patch) ** 2
    sd = {"cls_token": r(1, 1, D), "pos_embed": r(1, n + 1, D, s=0.5),
          "patch_embed.proj.weight": r(D, 3, patch, patch), "patch_embed.proj.bias": r(D),
          "norm.weight": 1 + r(D), "norm.bias": r(D)}
    for i in range(depth):
        b = f"blocks.{i}."
        sd.update({b + "norm1.weight": 1 + r(D), b + "norm1.bias": r(D),
                   b + "attn.qkv.weight": r(3 * D, D, s=0.2), b + "attn.qkv.bias": r(3 * D),
                   b + "attn.proj.weight": r(D, D, s=0.2), b + "attn.proj.bias": r(D),
                   b + "norm2.weight": 1 + r(D), b + "norm2.bias": r(D),
                   b + "mlp.fc1.weight": r(4 * D, D, s=0.2), b + "mlp.fc1.bias": r(4 * D),
                   b + "mlp.fc2.weight": r(D, 4 * D, s=0.2), b + "mlp.fc2.bias": r(D)})
    if with_decoder:  # what an MAE checkpoint holds beside the encoder
        sd.update({"mask_token": r(1, 1, 16), "decoder_embed.weight": r(16, D), "decoder_pos_embed": r(1, n + 1, 16),
                   "decoder_blocks.0.norm1.weight": r(16), "decoder_norm.weight": r(16),
                   "decoder_pred.weight": r(patch * patch * 3, 16)})
    return sd


def reference_vit(sd, x_uint8, heads, eps=1e-6):
    """timm's VisionTransformer forward (pre-norm blocks, cls token, final norm), written with plain tensor ops."""
    x = (x_uint8.float() / 255.0 - MEAN) / STD
    w = sd["patch_embed.proj.weight"]
    x = F.conv2d(x, w, sd["patch_embed.proj.bias"], stride=w.shape[-1]).flatten(2).transpose(1, 2)
    x = torch.cat([sd["cls_token"].expand(x.shape[0], -1, -1), x], dim=1) + sd["pos_embed"]
    D = x.shape[-1]
    depth = len({k.split(".")[1] for k in sd if k.startswith("blocks.")})
    for i in range(depth):
        p = lambda n: sd[f"blocks.{i}.{n}"]  # noqa: E731
        h = F.layer_norm(x, (D,), p("norm1.weight"), p("norm1.bias"), eps)
        qkv = h @ p("attn.qkv.weight").T + p("attn.qkv.bias")
        B, N, _ = qkv.shape
        q, k, v = qkv.view(B, N, 3, heads, D // heads).permute(2, 0, 3, 1, 4)
        a = torch.softmax(q @ k.transpose(-2, -1) / (D // heads) ** 0.5, dim=-1) @ v
        x = x + a.transpose(1, 2).reshape(B, N, D) @ p("attn.proj.weight").T + p("attn.proj.bias")
        h = F.layer_norm(x, (D,), p("norm2.weight"), p("norm2.bias"), eps)
        x = x + F.gelu(h @ p("mlp.fc1.weight").T + p("mlp.fc1.bias")) @ p("mlp.fc2.weight").T + p("mlp.fc2.bias")
    return F.layer_norm(x, (D,), sd["norm.weight"], sd["norm.bias"], eps)[:, 0]


@pytest.mark.parametrize("name", ["vc1", "mvp"])
def test_vit_loaders_match_reference(tmp_path, name):
    sd = _vit_state_dict()
    path = tmp_path / f"{name}.pth"
    # the release wraps the weights as {"model": ...}; MAE-style files also carry their argparse arguments
    torch.save({"model": sd, "args": argparse.Namespace(model="vit_base_patch16", mask_ratio=0.75), "epoch": 3}, path)
    enc = load_encoder(f"{name}:{path}")
    assert enc.embed_dim == 128 and enc.img_size == 32 and enc.input_size == 32
    x = _images(size=32)
    with torch.no_grad():
        torch.testing.assert_close(enc(x), reference_vit(sd, x, heads=2), atol=1e-4, rtol=1e-4)
        # other image sizes are resized to the model's own (VC-1 / MVP transforms resize to 224)
        small = _images(size=24)
        resized = F.interpolate(small.float(), size=(32, 32), mode="bilinear", align_corners=False, antialias=True)
        torch.testing.assert_close(enc(small), reference_vit(sd, resized, heads=2), atol=1e-3, rtol=1e-3)


def test_random_init_baseline_has_the_loaded_architecture(tmp_path):
    """probe --plot's baseline: a random init of the network the loader built (R3M: its ResNet depth; VC-1 / MVP:
    the same ViT), not ResNet18; ResNet18's weights and cache key stay those of ``--encoder random``."""
    from dynamo.eval.probes import random_init_arch, random_init_encoder

    sd = _vit_state_dict(D=64, depth=1, with_decoder=False)
    torch.save({"model": sd}, tmp_path / "vc1.pth")
    loaded = load_encoder(f"vc1:{tmp_path / 'vc1.pth'}")
    arch, kwargs = random_init_arch(f"vc1:{tmp_path / 'vc1.pth'}")
    enc = random_init_encoder(arch, kwargs, init_seed=0)
    assert arch == "vit" and (kwargs["embed_dim"], kwargs["depth"], kwargs["num_heads"]) == (64, 1, 1)
    assert {k: v.shape for k, v in enc.state_dict().items()} == {k: v.shape for k, v in loaded.state_dict().items()}
    assert not torch.equal(enc.blocks[0].attn.qkv.weight, loaded.blocks[0].attn.qkv.weight)
    assert enc.weights_hash.startswith("random-vit-0-") and enc.input_size == 32
    path, _ = _r3m_file(tmp_path, 34)
    assert random_init_arch(f"r3m:{path}") == ("resnet34", {})
    assert random_init_encoder("resnet34").embed_dim == 512 and len(random_init_encoder("resnet34").net.layer3) == 6
    assert random_init_arch("imagenet:x.pth") == ("resnet18", {}) and random_init_arch("random:3") is None
    assert random_init_encoder("resnet18").weights_hash == load_encoder("random").weights_hash == "random-resnet18-0"


def test_head_counts_follow_each_release():
    from dynamo.encoders.pretrained import MVP_HEADS, VC1_HEADS

    assert VC1_HEADS[384] == 6 and MVP_HEADS[384] == 12       # eai-vc vit_small vs mvp vit_s16
    assert VC1_HEADS[768] == MVP_HEADS[768] == 12


# ---- errors -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,where", [("r3m", "facebookresearch/r3m"), ("vc1", "dl.fbaipublicfiles.com/eai-vc"),
                                        ("mvp", "ir413/mvp")])
def test_missing_file_says_what_is_needed(tmp_path, name, where):
    with pytest.raises(DynamoError, match=where):
        load_encoder(f"{name}:{tmp_path / 'nothing.pt'}")


def test_wrong_layout_is_an_error(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"model": {"fc.weight": torch.zeros(2, 2)}}, path)
    for name in ("r3m", "vc1", "mvp"):
        with pytest.raises(DynamoError, match="not an? "):
            load_encoder(f"{name}:{path}")
    sd = _vit_state_dict(with_decoder=False)
    del sd["blocks.1.mlp.fc2.bias"]
    torch.save({"model": sd}, path)
    with pytest.raises(DynamoError, match="missing"):
        load_encoder(f"vc1:{path}")
