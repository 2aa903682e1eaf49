"""DynaMo's objective against hand computations, its ablations, and its EMA mode."""

import numpy as np
import pytest
import torch

from dynamo.config import ABLATIONS, make_config
from dynamo.ssl.dynamo import DynaMo, covariance_loss, dynamics_loss
from dynamo.ssl.ema import moco_beta


TINY = dict(arch="small_cnn", arch_kwargs={"embed_dim": 16, "width": 8}, n_layer=1, n_head=2, n_embd=8,
            obs_context=3, z_dim=4)


def tiny_cfg(ablation=None, **kw):
    return make_config("pusht", dict(TINY, **kw), ablation=ablation)


def test_covariance_loss_by_hand():
    S = torch.tensor([[1.0, 2.0], [3.0, 1.0], [2.0, 0.0]])
    # centred: [[-1, 1], [1, 0], [0, -1]] -> Cov = [[1, -0.5], [-0.5, 1]]; off-diagonal squares 0.5; / d = 0.25
    assert covariance_loss(S, "paper").item() == pytest.approx(0.25)
    assert covariance_loss(S).item() == pytest.approx(0.5 / 2)          # default: mean over the 2 off-diagonals
    X = torch.randn(7, 3, generator=torch.Generator().manual_seed(0)).double()
    C = np.cov(X.numpy(), rowvar=False)
    off = sum(C[i, j] ** 2 for i in range(3) for j in range(3) if i != j)
    assert covariance_loss(X, "paper").item() == pytest.approx(off / 3, rel=1e-5)
    assert covariance_loss(X, "offdiag_mean").item() == pytest.approx(off / 6, rel=1e-5)


def test_dynamics_loss_by_hand():
    pred = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    tgt = torch.tensor([[0.0, 2.0], [2.0, 2.0]])              # cos = 0 and 1
    assert dynamics_loss(pred, tgt).item() == pytest.approx(0.5)


@pytest.mark.parametrize("center", [False, True])
def test_forward_matches_equation_1(center):
    """The objective's loss equals Eq. 1 computed step by step, with z_t read at position t+1.
    With dyn_center (not in the paper) s^ and s* are first centred on the batch mean of the targets of each view."""
    torch.manual_seed(0)
    m = DynaMo(tiny_cfg(dyn_center=center), n_views=2).eval()
    frames = torch.randint(0, 255, (2, 3, 2, 3, 16, 16), dtype=torch.uint8)   # B=2, h=3, V=2
    out = m({"frames": frames})
    total_dyn, covs = [], []
    for v in range(2):
        s = torch.stack([m.encoder(frames[:, t, v]) for t in range(3)], dim=1)  # (B, h, d)
        q_out = m.inverse_dynamics(s)
        mu = s[:, 1:].reshape(-1, s.shape[-1]).mean(0) if center else torch.zeros(s.shape[-1])
        for t in range(2):                                                      # transitions t -> t+1
            z_t = q_out[:, : t + 2][:, t + 1]                                    # causal: saw s_{<=t+1}
            fd_in = torch.cat([s[:, : t + 1], q_out[:, 1: t + 2]], dim=-1)       # (s_{<=t}, z_{<=t})
            s_hat = m.forward_dynamics(fd_in)[:, t]
            assert torch.allclose(q_out[:, t + 1], z_t)
            cos = torch.nn.functional.cosine_similarity(s_hat - mu, s[:, t + 1] - mu, dim=-1)
            total_dyn.append(1 - cos)
        covs.append(s.reshape(-1, s.shape[-1]))
    dyn = torch.cat(total_dyn).mean()
    cov = covariance_loss(torch.cat(covs))                                      # one Cov over both views' frames
    assert out["dyn"].item() == pytest.approx(dyn.item(), abs=1e-5)
    assert out["loss"].item() == pytest.approx((dyn + 0.04 * cov).item(), abs=1e-5)


def test_causality_of_inverse_and_forward_models():
    torch.manual_seed(0)
    m = DynaMo(tiny_cfg(obs_context=4)).eval()
    s = torch.randn(2, 4, 16)
    s2 = s.clone()
    s2[:, 3] += 1.0                                            # change only the last frame
    z, z2 = m.transition_latent(s), m.transition_latent(s2)
    assert torch.allclose(z[:, :2], z2[:, :2]) and not torch.allclose(z[:, 2], z2[:, 2])


@pytest.mark.parametrize("ablation", [a for a in ABLATIONS if a != "full"])
def test_ablations_run_and_change_the_model(ablation):
    cfg = tiny_cfg(ablation=ablation, obs_context=2 if ablation == "short_context" else 3)
    torch.manual_seed(0)
    m = DynaMo(cfg)
    torch.manual_seed(0)
    full = DynaMo(tiny_cfg(obs_context=cfg.obs_context))
    frames = torch.randint(0, 255, (2, cfg.obs_context, 1, 3, 16, 16), dtype=torch.uint8)
    out = m({"frames": frames})
    assert torch.isfinite(out["loss"])
    out["loss"].backward()
    if ablation == "no_bottleneck":
        assert m.z_dim == m.encoder.embed_dim == 16
    if ablation == "no_cov":
        assert out["loss"].item() == pytest.approx(out["dyn"].item())
    if ablation == "no_stopgrad":   # same weights as the full model, but the gradient also flows through s*
        full({"frames": frames})["loss"].backward()
        g, g_full = m.encoder.net[0].weight.grad, full.encoder.net[0].weight.grad
        assert out["loss"].item() == pytest.approx(full({"frames": frames})["loss"].item(), abs=1e-6)
        assert not torch.allclose(g, g_full)
    if ablation in ("no_forward", "no_inverse"):
        assert m.forward_dynamics.cfg.in_dim == (4 if ablation == "no_forward" else 16)


def test_presets_hold_the_papers_values():
    bp = make_config("blockpush")
    assert (bp.obs_context, bp.target, bp.ema_beta, bp.fd_dropout, bp.z_dim) == (5, "ema", 0.99, 0.3, 16)
    assert (bp.n_layer, bp.n_head, bp.n_embd) == (4, 4, 72)
    pt = make_config("pusht")
    assert (pt.obs_context, pt.target, pt.z_dim, pt.n_layer, pt.n_embd) == (5, "simsiam", 8, 6, 120)
    assert (pt.lr, pt.weight_decay, pt.grad_clip, pt.batch_size, pt.epochs, pt.cov_coef) == (1e-4, 0.0, 0.1, 64, 40, 0.04)
    assert make_config("kitchen").obs_context == 2 and make_config("kitchen").z_dim == 64
    assert make_config("libero").schedule == "constant" and make_config("libero").z_dim == 32
    assert make_config("pusht_ft").lr == 1e-5 and make_config("libero_ft").target == "ema"
    assert make_config("pusht", {"z_dim": 3}).z_dim == 3


def test_moco_beta_schedule():
    assert moco_beta(0, 100, 0.99) == pytest.approx(0.99)
    assert moco_beta(100, 100, 0.99) == pytest.approx(1.0)
    assert 0.99 < moco_beta(50, 100, 0.99) < 1.0


def test_ema_mode_trains_the_inverse_model_and_moves_the_target():
    torch.manual_seed(0)
    m = DynaMo(tiny_cfg(target="ema"))
    inv0 = [p.detach().clone() for p in m.inverse_dynamics.parameters()]
    tgt0 = [p.detach().clone() for p in m.target_encoder.parameters()]
    opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-3)
    frames = torch.randint(0, 255, (4, 3, 1, 3, 16, 16), dtype=torch.uint8)
    for step in range(3):
        out = m({"frames": frames})
        opt.zero_grad()
        out["loss"].backward()
        assert all(p.grad is None for p in m.target_encoder.parameters())
        opt.step()
        m.on_step(step + 1, 10)
    assert any(not torch.equal(a, b) for a, b in zip(inv0, m.inverse_dynamics.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(tgt0, m.target_encoder.parameters()))


@pytest.mark.parametrize("cov_views", ["joint", "per_view"])
def test_segments_equal_encoding_each_window_separately(cov_views):
    """Frame reuse: encoding each frame of a segment once and training on all of its windows gives the loss and
    the gradients of encoding every (valid) window separately (an encoder without batch statistics: eval mode)."""
    torch.manual_seed(0)
    m = DynaMo(tiny_cfg(cov_views=cov_views), n_views=2).eval()
    S, L, h = 3, 7, 3
    frames = torch.randint(0, 255, (S, L, 2, 3, 16, 16), dtype=torch.uint8)
    valid = torch.ones(S, L - h + 1, dtype=torch.bool)
    valid[2, 3:] = False                                      # the last segment runs past its episode's end
    index = torch.nonzero(valid.reshape(-1)).squeeze(1)      # what the loader also sends (no host sync on CUDA)
    assert m({"frames": frames, "valid": valid})["loss"].item() == pytest.approx(
        m({"frames": frames, "valid": valid, "window_index": index})["loss"].item(), abs=1e-7)
    out = m({"frames": frames, "valid": valid, "window_index": index})
    out["loss"].backward()
    g_seg = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    wins = torch.stack([frames[i, j:j + h] for i in range(S) for j in range(L - h + 1) if valid[i, j]])
    ref = m({"frames": wins})                                 # (11 windows, h, V, ...): today's one-window samples
    ref["loss"].backward()
    assert out["loss"].item() == pytest.approx(ref["loss"].item(), abs=1e-6)
    assert out["cov"].item() == pytest.approx(ref["cov"].item(), rel=1e-5)
    for g, p in zip(g_seg, m.parameters()):
        assert torch.allclose(g, p.grad, atol=1e-6, rtol=1e-4)


def test_cov_default_is_the_public_implementations():
    """Every paper preset: mean over the d(d-1) off-diagonal entries, one Cov over the frames of all views."""
    torch.manual_seed(0)
    m = DynaMo(tiny_cfg(), n_views=2).eval()
    frames = torch.randint(0, 255, (2, 3, 2, 3, 16, 16), dtype=torch.uint8)
    s = m.encode_frames(frames).float()                       # (B, h, V, d)
    assert m.cfg.cov_norm == "offdiag_mean" and m.cfg.cov_views == "joint"
    C = torch.cov(s.reshape(-1, s.shape[-1]).T)               # all frames of all views together, as torch.cov
    d = C.shape[0]
    expect = (C.pow(2).sum() - C.diagonal().pow(2).sum()) / (d * (d - 1))
    assert m({"frames": frames})["cov"].item() == pytest.approx(expect.item(), rel=1e-5)
    paper = tiny_cfg(cov_norm="paper", cov_views="per_view")
    assert (paper.cov_norm, paper.cov_views) == ("paper", "per_view")
