"""Policy heads on frozen features: fitting, save/load, multimodality, the CLI and the deployable policy."""

import numpy as np
import pytest
import torch

from dynamo.data.windows import PolicyWindows
from dynamo.policies import fit, load_model, make_policy_config, make_policy, save_policy

# tiny models: every fit here is a few hundred CPU steps
TINY = {
    "mlp": dict(hidden_dim=64, depth=2, obs_horizon=2, pred_horizon=4, action_horizon=2, lr=3e-3),
    "knn": dict(k=1, pred_horizon=4, action_horizon=4),
    "vqbet": dict(n_layer=2, n_head=2, n_embd=32, dropout=0.0, vq_dim=32, vq_hidden=64, obs_horizon=2,
                  pred_horizon=4, action_horizon=4, lr=3e-3, weight_decay=0.0, vqvae_steps=100, vqvae_lr=3e-3),
    "diffusion": dict(n_layer=2, n_head=2, n_emb=32, obs_horizon=2, pred_horizon=4, action_horizon=4, lr=3e-3,
                      num_inference_steps=10),
}
POLICIES = list(TINY)


def line_world(episodes=12, T=10, seed=0):
    """x_{t+1} = x_t + a_t with a_t = -0.2 x_t: every future action is a function of the current state."""
    rng = np.random.default_rng(seed)
    S, A = [], []
    for _ in range(episodes):
        x = rng.uniform(-1, 1, size=2)
        for _ in range(T):
            a = -0.2 * x
            S.append(x.copy())
            A.append(a)
            x = x + a
    ends = np.arange(1, episodes + 1) * T
    return np.asarray(S, np.float32), np.asarray(A, np.float32), ends


def two_mode_world(episodes=40, T=12, seed=0):
    """Observation carries no information; half the episodes act +1 throughout, half -1."""
    rng = np.random.default_rng(seed)
    S = rng.normal(0, 0.01, size=(episodes * T, 2)).astype(np.float32)
    A = np.concatenate([np.full((T, 1), 1.0 if e % 2 else -1.0) for e in range(episodes)]).astype(np.float32)
    return S, A, np.arange(1, episodes + 1) * T


def build(name, feats, acts, **kw):
    cfg = make_policy_config(name, None, obs_dim=feats.shape[1], action_dim=acts.shape[1], batch_size=32, warmup_steps=10,
                      **{**TINY[name], **kw})
    return make_policy(name, cfg)


def test_windows_stay_inside_episodes():
    feats = np.arange(10, dtype=np.float32)[:, None]
    acts = np.arange(10, dtype=np.float32)[:, None] + 100
    w = PolicyWindows(feats, acts, np.array([4, 10]), obs_horizon=3, pred_horizon=3)
    b = w.batch(torch.arange(10))
    # step 4 starts episode 2: its history repeats step 4, not steps 2-3 of episode 1
    assert b["obs"][4, :, 0].tolist() == [4, 4, 4]
    assert b["obs"][5, :, 0].tolist() == [4, 4, 5]
    # step 3 ends episode 1: its chunk repeats its own last action instead of running into episode 2
    assert b["action"][3, -1, :, 0].tolist() == [103, 103, 103]
    assert b["action"][1, -1, :, 0].tolist() == [101, 102, 103]
    assert b["goal"][:, 0].tolist() == [3] * 4 + [9] * 6


@pytest.mark.parametrize("name", POLICIES)
def test_policy_fits_tiny_dataset(name):
    torch.manual_seed(0)
    feats, acts, ends = line_world()
    steps = {"mlp": 300, "knn": 0, "vqbet": 250, "diffusion": 300}[name]
    pol = build(name, feats, acts, steps=steps)
    w = PolicyWindows(feats, acts, ends, pol.config.obs_horizon, pol.config.pred_horizon)
    fit(pol, w, progress=False)
    # held-out episodes of the same world
    f2, a2, e2 = line_world(episodes=6, seed=1)
    w2 = PolicyWindows(f2, a2, e2, pol.config.obs_horizon, pol.config.pred_horizon)
    b = w2.batch(torch.arange(len(w2)))
    pred = pol.act_chunk(b["obs"], b["goal"])
    target = b["action"][:, -1]
    err = (pred - target).abs().mean().item()
    baseline = (target - target.mean((0, 1))).abs().mean().item()
    assert err < 0.5 * baseline, (name, err, baseline)


def test_a_nan_gradient_with_a_finite_loss_stops_the_fit_before_its_update():
    """A finite loss whose gradient is NaN (0 * sqrt(0 * sum(w)): its derivative is 0 * inf) stops the fit with
    the step named, before the update would make every weight NaN (and, at the last step, be saved)."""
    import dataclasses

    from dynamo.errors import DynamoError
    feats, acts, ends = line_world(episodes=4)
    pol = build("mlp", feats, acts, steps=20)
    w = PolicyWindows(feats, acts, ends, pol.config.obs_horizon, pol.config.pred_horizon)
    real_phases, calls = pol.phases, {"n": 0}

    def phases(total):
        out = []
        for ph in real_phases(total):
            def loss_fn(batch, real=ph.loss_fn, params=ph.params):
                calls["n"] += 1
                loss, parts = real(batch)
                if calls["n"] == 5:
                    loss = loss + 0.0 * torch.sqrt(0.0 * params[0].sum())
                return loss, parts
            out.append(dataclasses.replace(ph, loss_fn=loss_fn))
        return out
    pol.phases = phases
    with pytest.raises(DynamoError, match=r"gradient norm is nan at step 5/20 of phase"):
        fit(pol, w, progress=False)
    assert all(torch.isfinite(p).all() for p in pol.parameters())


@pytest.mark.parametrize("name", POLICIES)
def test_save_load_round_trip_identical_actions(tmp_path, name):
    feats, acts, ends = line_world(episodes=4)
    pol = build(name, feats, acts, steps={"vqbet": 110}.get(name, 20))
    w = PolicyWindows(feats, acts, ends, pol.config.obs_horizon, pol.config.pred_horizon)
    fit(pol, w, progress=False)
    save_policy(pol, tmp_path / "p", {"encoder": "state"})
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["policy.json", "policy.safetensors"]
    pol2, meta = load_model(tmp_path / "p")
    assert meta["policy"] == name and meta["encoder"] == "state"
    b = w.batch(torch.arange(0, len(w), 7))
    torch.manual_seed(1)
    a1 = pol.act_chunk(b["obs"], b["goal"])
    torch.manual_seed(1)
    a2 = pol2.act_chunk(b["obs"], b["goal"])
    assert torch.equal(a1, a2)


@pytest.mark.parametrize("name", ["vqbet", "diffusion", "mlp"])
def test_two_modes(name):
    """VQ-BeT and Diffusion Policy sample both modes; the MLP regresses to their mean."""
    torch.manual_seed(0)
    feats, acts, ends = two_mode_world()
    pol = build(name, feats, acts, steps={"vqbet": 300, "diffusion": 400, "mlp": 200}[name])
    w = PolicyWindows(feats, acts, ends, pol.config.obs_horizon, pol.config.pred_horizon)
    fit(pol, w, progress=False)
    b = w.batch(torch.arange(0, len(w), 2))
    torch.manual_seed(0)
    first = pol.act_chunk(b["obs"], b["goal"])[:, 0, 0]           # (B,) first action of each sampled chunk
    near_pos = (first - 1).abs() < 0.35
    near_neg = (first + 1).abs() < 0.35
    if name == "mlp":
        assert first.abs().mean() < 0.35, first[:10]
        assert (near_pos | near_neg).float().mean() < 0.2
    else:
        assert near_pos.float().mean() > 0.2 and near_neg.float().mean() > 0.2, (near_pos.float().mean(), near_neg.float().mean())
        assert (near_pos | near_neg).float().mean() > 0.8


def test_goal_conditioned_vqbet_uses_goal():
    """Goal = the episode's last state: with it the two-mode world is no longer ambiguous."""
    torch.manual_seed(0)
    T, E = 12, 30
    feats, acts = [], []
    for e in range(E):
        sign = 1.0 if e % 2 else -1.0
        x = np.zeros((T, 2), np.float32)
        x[:, 0] = sign * np.arange(T) / T                          # the state drifts towards the side it goes to
        feats.append(x)
        acts.append(np.full((T, 1), sign, np.float32))
    feats, acts = np.concatenate(feats), np.concatenate(acts)
    ends = np.arange(1, E + 1) * T
    pol = build("vqbet", feats, acts, steps=250, goal_conditioned=True)
    w = PolicyWindows(feats, acts, ends, pol.config.obs_horizon, pol.config.pred_horizon)
    fit(pol, w, progress=False)
    starts = torch.tensor([0, T])                                   # first steps of a -1 and a +1 episode
    b = w.batch(starts)
    pred = pol.act_chunk(b["obs"], b["goal"])[:, 0, 0]
    assert pred[0] < -0.5 and pred[1] > 0.5, pred


def test_cli_train_policy_and_deploy(tmp_path, toy_store):
    """dynamo train-policy --encoder state writes a folder that load_policy deploys on env observations."""
    import json

    import dynamo
    from dynamo.cli import main

    out = tmp_path / "pol"
    rc = main(["train-policy", "--encoder", "state", "--data", str(toy_store.path), "--policy", "mlp", "--steps", "30",
               "--out", str(out), "--set", "hidden_dim=32", "--set", "depth=2", "--no-progress", "--json"])
    assert rc == 0
    meta = json.loads((out / "policy.json").read_text())
    assert meta["encoder"] == "state" and meta["image_size"] == [32, 32] and meta["config"]["hidden_dim"] == 32
    assert (out / "tb").is_dir() and any((out / "tb").iterdir())
    pol = dynamo.load_policy(out)
    ep = toy_store.episode(0)
    pol.reset()
    acts = [pol.act({"pixels": ep["frames"][t], "state": ep["state"][t]}) for t in range(7)]
    assert all(a.shape == (toy_store.array("action").shape[1],) and a.dtype == np.float32 for a in acts)
    # the queue: chunks of action_horizon actions, re-planned from the history, reproducible after reset()
    pol.reset()
    again = [pol.act({"pixels": ep["frames"][t], "state": ep["state"][t]}) for t in range(7)]
    assert np.array_equal(np.stack(acts), np.stack(again))


def test_deploy_with_pixel_encoder_matches_cache(tmp_path, toy_store):
    """A policy on a frozen image encoder: deploy-time features equal the cached training features."""
    from dynamo.encoders import SmallCNNEncoder, save_encoder
    from dynamo.policies import train_policy
    from dynamo.policies.deploy import load_policy

    torch.manual_seed(0)
    run = tmp_path / "run"
    save_encoder(SmallCNNEncoder(embed_dim=16, width=8), run, {"arch": "small_cnn", "arch_kwargs": {"embed_dim": 16, "width": 8}})
    out = tmp_path / "pol"
    summary = train_policy(toy_store.path, str(run), "knn", out, overrides={"k": 1, "proprio_dims": 2},
                           progress=False, tensorboard=False)
    assert summary["embed_dim"] == 16 and summary["proprio_dims"] == 2
    pol = load_policy(out)
    ep = toy_store.episode(0)
    f = pol.featurize({"pixels": ep["frames"][3], "state": ep["state"][3]})
    assert f.shape == (18,)
    keys = pol.model.obs_norm.unnormalize(pol.model.keys)              # stored training features, raw
    assert torch.allclose(torch.as_tensor(f), keys[3], atol=1e-4)
    # 1-NN on a training frame returns that frame's chunk: the recorded actions
    pol.reset()
    a = pol.act({"pixels": ep["frames"][0], "state": ep["state"][0]})
    assert np.allclose(a, ep["action"][0], atol=1e-4)


def test_unknown_settings_are_user_errors():
    from dynamo import DynamoError

    with pytest.raises(DynamoError, match="unknown mlp setting hiden_dim"):
        make_policy_config("mlp", None, hiden_dim=3)
    with pytest.raises(DynamoError, match="no preset"):
        make_policy_config("mlp", "nope", strict=True)
    assert make_policy_config("vqbet", "blockpush").obs_horizon == 3 and make_policy_config("vqbet", "toy").obs_horizon == 5
    with pytest.raises(DynamoError, match="unknown policy"):
        make_policy_config("bet", None)
    with pytest.raises(DynamoError, match="action_horizon"):
        make_policy("mlp", make_policy_config("mlp", None, obs_dim=2, action_dim=2, pred_horizon=4, action_horizon=6))


def test_knn_proprio_share_decides_the_neighbour():
    """kNN with proprio_share: the last k dims carry that share of the distance (Push-T: the agent position)."""
    rng = np.random.default_rng(0)
    N, De = 40, 30
    emb = rng.normal(size=(N, De)).astype(np.float32)
    pro = rng.normal(size=(N, 2)).astype(np.float32)
    feats = np.concatenate([emb, pro], 1)
    acts = np.arange(N, dtype=np.float32)[:, None]                 # the action names its frame
    i, j = 3, 17
    pro[j] = pro[i] + 2.0                                          # frames i and j: agent positions far apart
    feats = np.concatenate([emb, pro], 1)
    q = torch.as_tensor(np.concatenate([emb[j], pro[i]]))[None, None]   # frame j's embedding, frame i's proprio
    picked = {}
    for share in (None, 0.9):
        pol = build("knn", feats, acts, pred_horizon=1, action_horizon=1, proprio_dims=2, proprio_share=share)
        pol.prepare(PolicyWindows(feats, acts, np.array([N]), 1, 1))
        picked[share] = round(float(pol.act_chunk(q)[0, 0, 0]))
    assert picked[None] == j            # 30 matching embedding dims outweigh 2 proprio dims
    assert picked[0.9] == i             # with 90% of the distance on proprio, the agent position decides
    # the share holds on average: scaled proprio dims carry s / (1 - s) of the embedding dims' squared distance
    pol = build("knn", feats, acts, pred_horizon=1, action_horizon=1, proprio_dims=2, proprio_share=0.5)
    pol.prepare(PolicyWindows(feats, acts, np.array([N]), 1, 1))
    d = (pol.keys[:, None] - pol.keys[None]) ** 2                   # (N, N, D)
    ratio = float(d[..., -2:].sum() / d[..., :-2].sum())
    assert 0.7 < ratio < 1.4, ratio


def test_vqbet_cpu_defaults_per_env_are_the_calibrated_rows():
    """The env defaults are the CPU rows measured in docs/results/<env>-vqbet-cpu; the paper's rows stay by name."""
    from dynamo.experiments.tables import PAPER_POLICY_PRESET, POLICY_PRESET

    pusht = make_policy_config("vqbet", "pusht")
    assert (pusht.steps, pusht.n_layer, pusht.n_embd, pusht.temperature) == (24000, 3, 96, 1.0)
    assert (pusht.obs_horizon, pusht.pred_horizon, pusht.action_horizon) == (5, 5, 5)
    bp = make_policy_config("vqbet", "blockpush")
    assert (bp.steps, bp.n_layer, bp.n_embd, bp.batch_size, bp.lr, bp.temperature) == (24000, 3, 96, 128, 5e-4, 0.1)
    assert (bp.obs_horizon, bp.pred_horizon, bp.action_horizon) == (3, 1, 1)
    paper = make_policy_config("vqbet", "blockpush-paper")                   # Table 11's Block Pushing row
    assert (paper.batch_size, paper.lr, paper.weight_decay, paper.obs_horizon, paper.pred_horizon) == (64, 1e-4, 0.0, 3, 1)
    assert (paper.n_layer, paper.n_embd, paper.temperature, paper.steps) == (6, 120, 1.0, None)
    assert POLICY_PRESET["blockpush"] == "blockpush" and PAPER_POLICY_PRESET["blockpush"] == "blockpush-paper"
    kit = make_policy_config("vqbet", "kitchen")                            # docs/results/kitchen-vqbet-cpu
    assert (kit.steps, kit.epochs, kit.n_layer, kit.n_embd, kit.batch_size, kit.lr, kit.temperature) == \
        (None, 28, 3, 96, 128, 5e-4, 0.1)
    # 28 passes over the windows: ~6,000 prior steps on the 100 demos of docs/results, ~34,000 on the paper's 566
    assert (kit.total_steps(27750), kit.total_steps(156039)) == (6076, 34160)
    assert make_policy_config("vqbet", "kitchen", steps=6000).total_steps(156039) == 6000     # --steps still wins
    assert (kit.obs_horizon, kit.pred_horizon, kit.action_horizon, kit.input_noise) == (10, 1, 1, 0.05)
    kp = make_policy_config("vqbet", "kitchen-paper")                        # Table 11's kitchen row
    assert (kp.batch_size, kp.lr, kp.obs_horizon, kp.n_layer, kp.temperature) == (2048, 5.5e-5, 10, 6, 1.0)
    assert PAPER_POLICY_PRESET["kitchen"] == "kitchen-paper"


def test_vqbet_sequential_codes_tell_the_later_layers_the_primary_code():
    """With sequential_codes the secondary logits are p(c_2 | y, c_1): trained on the true c_1, chosen after it at
    inference; the default keeps one independent head for every layer."""
    torch.manual_seed(0)
    feats, acts, ends = two_mode_world()
    assert make_policy_config("vqbet", None).sequential_codes is False
    pol = build("vqbet", feats, acts, steps=300, sequential_codes=True, temperature=0.0)
    assert not hasattr(build("vqbet", feats, acts), "next_code_head")
    w = PolicyWindows(feats, acts, ends, pol.config.obs_horizon, pol.config.pred_horizon)
    fit(pol, w, progress=False)
    pol.eval()
    b = pol.normalize_batch(w.batch(torch.arange(0, len(w), 3)), train=False)
    with torch.no_grad():
        y = pol._trunk(b["obs"], b["goal"])[:, -1]                              # (B, E)
        codes = pol.choose_codes(y, 0.0)
        c1 = pol.code_head(y).argmax(-1)
        told = torch.cat([y, torch.nn.functional.one_hot(c1, pol.config.vq_codes).float()], -1)
        assert torch.equal(codes[:, 0], c1)
        assert torch.equal(codes[:, 1], pol.next_code_head(told).argmax(-1))     # the secondary told the chosen c_1
        # the training loss's secondary term reads the true primary code (teacher forcing), by hand:
        true = pol.vqvae.codes(b["action"][:, -1])
        logits = pol._logits(y, true[:, 0])
        other = pol._logits(y, (true[:, 0] + 1) % pol.config.vq_codes)
        assert torch.equal(logits[:, 0], other[:, 0]) and not torch.allclose(logits[:, 1], other[:, 1])
    # argmax codes at a 50/50 fork: every action on one of the two modes (+1, -1), none between them
    first = pol.act_chunk(w.batch(torch.arange(0, len(w), 3))["obs"])[:, 0, 0]
    assert ((first - 1).abs() < 0.35).logical_or((first + 1).abs() < 0.35).all(), first
