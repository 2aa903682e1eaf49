"""Does the encoder see what matters? Probes on frozen embeddings, always scored on held-out episodes.

- linear: ridge regression from standardised embeddings to each ground-truth state dimension, fit on the
  training episodes (ridge strength chosen on an inner split of them), out-of-sample R^2 on the held-out
  episodes: 1 - SSE / SS about the training mean (0 = no better than predicting the training mean).
- knn: the paper's Fig. 2 as a number. For each held-out frame, its k nearest training frames in embedding
  space (Euclidean); the mean absolute state error between the frame and its neighbours, per state dimension,
  beside the same error for k random training frames (what an encoder that sees nothing would give).
- nn_action_mse: the action of the nearest training frame as a prediction of the held-out frame's action.

The split is :func:`dynamo.data.windows.split_episodes` with the pretraining defaults (seed 0, 10%), so a
run's held-out episodes are the probe's held-out episodes and the encoder never trained on them.
"""

from __future__ import annotations

import numpy as np

from dynamo.errors import DynamoError
from dynamo.data.store import EpisodeStore, resolve_env
from dynamo.data.windows import split_episodes


def _episode_mask(store: EpisodeStore, episodes: np.ndarray) -> np.ndarray:
    m = np.zeros(store.n_steps, dtype=bool)
    for e in episodes:
        m[store.episode_starts[e]:store.episode_ends[e]] = True
    return m


def ridge_fit(X: np.ndarray, Y: np.ndarray, alpha: float) -> np.ndarray:
    """W minimising |[X 1] W - Y|^2 + alpha |W_x|^2 (bias unpenalised), via the normal equations in float64."""
    X1 = np.concatenate([X, np.ones((len(X), 1))], 1).astype(np.float64)
    reg = alpha * np.eye(X1.shape[1])
    reg[-1, -1] = 0.0
    return np.linalg.solve(X1.T @ X1 + reg, X1.T @ Y.astype(np.float64))


def ridge_predict(X: np.ndarray, W: np.ndarray) -> np.ndarray:
    return np.concatenate([X, np.ones((len(X), 1))], 1) @ W


def r2_score(y: np.ndarray, yhat: np.ndarray, y_ref_mean: np.ndarray | None = None) -> np.ndarray:
    """Per-column R^2 = 1 - SSE / SST. Out of sample, SST is taken about ``y_ref_mean`` (the training mean):
    the gain over predicting the training mean, which stays meaningful when a dimension is nearly constant
    in the held-out episodes (e.g. a per-episode target position)."""
    sse = ((y - yhat) ** 2).sum(0)
    ref = y.mean(0) if y_ref_mean is None else y_ref_mean
    sst = ((y - ref) ** 2).sum(0)
    return 1.0 - sse / np.maximum(sst, 1e-12)


def heldout_spread(Ytr: np.ndarray, Yte: np.ndarray) -> np.ndarray:
    """Per column, the held-out targets' RMS distance from the training mean over the training std. The R^2 above
    divides by that spread: where it is small (a knob that barely turns in the held-out episodes), the R^2 is the
    probe's error over almost nothing and reads as a large negative number whatever the embedding holds."""
    rms = np.sqrt(((Yte - Ytr.mean(0)) ** 2).mean(0))
    return rms / np.maximum(Ytr.std(0), 1e-12)


# Below this held-out spread (of the training std) a dimension's R^2 is flagged: there a probe whose error is 0.3 of
# the training std (a good probe here: R^2 ~0.9 on a dimension that moves) already scores R^2 <= 0.
LOW_SPREAD = 0.3


def fit_linear_probe(Xtr, Ytr, ep_tr=None, alphas=(1e-2, 1e-1, 1, 10, 100, 1000)):
    """A ridge read-out of Ytr from standardised Xtr: (predict, alpha), where predict(X) -> Yhat. The alpha is chosen
    on an inner episode split of the training data (every 5th episode of ``ep_tr``), never on held-out episodes.
    Features whose training std is under 1e-2 x the mean std are left out (constant to the probe): a unit nearly
    never on in the training frames (a ReLU of a random network) would otherwise be scaled up by its own tiny std and
    swamp the prediction of a held-out frame that turns it on."""
    sd = Xtr.std(0)
    keep = sd >= 1e-2 * max(float(sd.mean()), 1e-12)
    mu, sd = Xtr.mean(0)[keep], sd[keep]
    Z = (Xtr[:, keep] - mu) / sd
    if ep_tr is not None and len(np.unique(ep_tr)) >= 4:
        inner_val = np.isin(ep_tr, np.unique(ep_tr)[:: 5])
        scores = []
        for a in alphas:
            W = ridge_fit(Z[~inner_val], Ytr[~inner_val], a)
            scores.append(r2_score(Ytr[inner_val], ridge_predict(Z[inner_val], W), Ytr[~inner_val].mean(0)).mean())
        alpha = alphas[int(np.argmax(scores))]
    else:
        alpha = 1.0
    W = ridge_fit(Z, Ytr, alpha)
    return (lambda X: ridge_predict((X[:, keep] - mu) / sd, W)), alpha


def linear_probe(Xtr, Ytr, Xte, Yte, ep_tr=None, alphas=(1e-2, 1e-1, 1, 10, 100, 1000)) -> np.ndarray:
    """Per-column held-out R^2 of :func:`fit_linear_probe`."""
    predict, _ = fit_linear_probe(Xtr, Ytr, ep_tr, alphas)
    return r2_score(Yte, predict(Xte), Ytr.mean(0))


def knn_indices(Xq: np.ndarray, Xdb: np.ndarray, k: int, chunk: int = 1024) -> np.ndarray:
    """Indices of the k nearest rows of Xdb for each row of Xq (squared Euclidean), (len(Xq), k)."""
    import torch

    q, db = torch.from_numpy(Xq).double(), torch.from_numpy(Xdb).double()
    out = []
    for i in range(0, len(q), chunk):
        d = torch.cdist(q[i:i + chunk], db)
        out.append(d.topk(min(k, len(db)), dim=1, largest=False).indices.numpy())
    return np.concatenate(out)


def probe_embeddings(emb: np.ndarray, store: EpisodeStore, k: int = 20, val_fraction: float = 0.1, seed: int = 0,
                     max_test: int | None = 4000) -> dict:
    if not store.has_state:
        raise DynamoError(f"{store.path}: probes need ground-truth state (data/state)")
    if len(emb) != store.n_steps:
        raise DynamoError(f"embeddings have {len(emb)} rows, {store.path} has {store.n_steps} steps")
    if not np.isfinite(emb).all():
        raise DynamoError("embeddings contain NaN/inf: the encoder's weights are broken")
    train_eps, test_eps = split_episodes(store.n_episodes, val_fraction, seed)
    if len(test_eps) == 0:
        raise DynamoError(f"{store.path}: needs at least 2 episodes to hold some out for probing")
    mtr, mte = _episode_mask(store, train_eps), _episode_mask(store, test_eps)
    ep_id = np.repeat(np.arange(store.n_episodes), store.episode_lengths)
    state = store.array("state")
    Xtr, Ytr, Xte, Yte = emb[mtr], state[mtr], emb[mte], state[mte]
    rng = np.random.default_rng(seed)
    if max_test and len(Xte) > max_test:
        sel = np.sort(rng.choice(len(Xte), max_test, replace=False))
        Xte_k, Yte_k = Xte[sel], Yte[sel]
        act_te = store.array("action")[mte][sel] if store.has_action else None
    else:
        Xte_k, Yte_k = Xte, Yte
        act_te = store.array("action")[mte] if store.has_action else None

    r2 = linear_probe(Xtr, Ytr, Xte, Yte, ep_tr=ep_id[mtr])
    spread = heldout_spread(Ytr, Yte)
    nrmse = np.sqrt(np.maximum(1.0 - r2, 0.0)) * spread          # the probe's RMS error over the training std
    nn = knn_indices(Xte_k, Xtr, k)                                          # (n_test, k)
    knn_err = np.abs(Ytr[nn] - Yte_k[:, None]).mean(axis=(0, 1))
    rand = rng.integers(0, len(Xtr), size=nn.shape)
    rand_err = np.abs(Ytr[rand] - Yte_k[:, None]).mean(axis=(0, 1))
    out = {
        "linear_r2": r2.tolist(),
        "linear_r2_mean": float(r2.mean()),
        "heldout_spread": spread.tolist(),
        "low_spread_dims": np.flatnonzero(spread < LOW_SPREAD).tolist(),
        "linear_rmse_over_std": nrmse.tolist(),
        "knn_k": k,
        "knn_error": knn_err.tolist(),
        "knn_error_random": rand_err.tolist(),
        "knn_error_ratio": (knn_err / np.maximum(rand_err, 1e-12)).tolist(),
        "n_train_frames": int(mtr.sum()),
        "n_test_frames": int(mte.sum()),
        "test_episodes": test_eps.tolist(),
    }
    if act_te is not None:
        act_tr = store.array("action")[mtr]
        out["nn_action_mse"] = float(((act_tr[nn[:, 0]] - act_te) ** 2).mean())
        out["mean_action_mse"] = float(((act_tr.mean(0) - act_te) ** 2).mean())  # predicting the mean action
    names = store.attrs.get("state_names")
    if names:
        out["state_names"] = list(names)
    return out


def probe(encoder_spec: str, data, k: int = 20, val_fraction: float = 0.1, seed: int = 0, device=None,
          progress: bool = False, env: str | None = None) -> dict:
    """Probes of ``encoder_spec``'s embeddings of ``data`` (:func:`probe_embeddings`), with the store's env
    (``env``: checked against the one it records, :func:`dynamo.data.store.resolve_env`) and where it came from."""
    from dynamo.encoders import load_encoder
    from dynamo.data.features import embed_store

    store = EpisodeStore(data)
    env, env_source = resolve_env(store, env, has_preset=False)
    enc = load_encoder(encoder_spec, device=device or "cpu")
    emb = embed_store(store, enc, batch_size=256, device=device or "cpu", progress=progress)  # cached beside the data
    out = probe_embeddings(emb, store, k=k, val_fraction=val_fraction, seed=seed)
    out["encoder"] = encoder_spec
    out["env"], out["env_source"] = env, env_source
    out["embed_std"] = float(emb.std(0).mean())
    unit = emb / np.maximum(np.linalg.norm(emb, axis=1, keepdims=True), 1e-12)
    out["embed_dir_std"] = float(unit.std(0).mean() * np.sqrt(emb.shape[1]))   # see dynamo.ssl.base.direction_std
    return out


def random_init_arch(encoder_spec: str) -> tuple[str, dict] | None:
    """The architecture (name, kwargs) whose random init is the fair baseline of ``encoder_spec``: a run folder's own
    (its encoder.json), that of the network a ``NAME:PATH`` loader builds (R3M: its ResNet depth; VC-1 / MVP: the
    same ViT), ResNet18 for ImageNet weights; None when the encoder is a random init itself, or when its loader
    says nothing of its architecture."""
    import json
    from pathlib import Path

    from dynamo.encoders import PRETRAINED_LOADERS, load_encoder

    spec = str(encoder_spec)
    if spec == "random" or spec.startswith("random:"):
        return None
    cfg_path = Path(spec) / "encoder.json"
    if cfg_path.is_file():
        try:
            cfg = json.loads(cfg_path.read_text())
            return str(cfg.get("arch", "resnet18")), dict(cfg.get("arch_kwargs") or {})
        except (ValueError, TypeError, AttributeError):
            raise DynamoError(f"{cfg_path}: not an encoder config (expected a JSON object with arch and "
                              "arch_kwargs)") from None
    if ":" in spec and spec.split(":", 1)[0] in PRETRAINED_LOADERS:
        enc = load_encoder(spec)                            # the architecture is read off the network built
        arch = getattr(enc, "arch", None)
        return (str(arch), dict(getattr(enc, "arch_kwargs", None) or {})) if arch else None
    return "resnet18", {}


def random_init_encoder(arch: str = "resnet18", arch_kwargs: dict | None = None, init_seed: int = 0):
    """``arch`` at random init (torch seed ``init_seed``), with the content key the embedding cache reads (ResNet18
    with no kwargs: the same weights and key as ``--encoder random``). Beside :func:`dynamo.encoders.build_encoder`'s
    names, ``resnet34`` / ``resnet50`` / ``resnet101`` (R3M's) and ``vit`` (a ViTEncoder of ``arch_kwargs``)."""
    import json
    import re

    import torch

    from dynamo.encoders import ARCHS, build_encoder
    from dynamo.encoders.pretrained import ResNetEncoder
    from dynamo.encoders.vit import ViTEncoder

    kwargs = dict(arch_kwargs or {})
    torch.manual_seed(init_seed)
    if arch == "vit":
        enc = ViTEncoder(**kwargs)
    elif arch not in ARCHS and (m := re.fullmatch(r"resnet(\d+)", arch)):
        enc = ResNetEncoder(int(m.group(1)), **kwargs)
    else:
        enc = build_encoder(arch, **kwargs)
    enc = enc.eval()
    enc.weights_hash = f"random-{arch}-{init_seed}" + (f"-{json.dumps(kwargs, sort_keys=True)}" if kwargs else "")
    return enc


def probe_random_init(data, arch: str = "resnet18", arch_kwargs: dict | None = None, init_seed: int = 0, k: int = 20,
                      val_fraction: float = 0.1, seed: int = 0, device=None, progress: bool = False) -> dict:
    """:func:`probe` of ``arch`` at random init (torch seed ``init_seed``): the baseline a pretrained encoder of
    that architecture has to beat. Its embeddings are cached beside the data like any encoder's."""
    from dynamo.data.features import embed_store

    enc = random_init_encoder(arch, arch_kwargs, init_seed).to(device or "cpu")
    store = EpisodeStore(data)
    emb = embed_store(store, enc, batch_size=256, device=device or "cpu", progress=progress)
    out = probe_embeddings(emb, store, k=k, val_fraction=val_fraction, seed=seed)
    out["encoder"] = f"random init ({arch})"
    out["embed_std"] = float(emb.std(0).mean())
    return out


def format_probe(r: dict) -> str:
    """A probe result as a table: per state dimension its R^2, kNN error, random-match error and their ratio."""
    names = r.get("state_names") or [f"s{i}" for i in range(len(r["linear_r2"]))]
    w = max(10, max(len(n) for n in names) + 1)
    lines = [f"{'state':<{w}} {'R^2':>7} {'kNN err':>9} {'random':>9} {'ratio':>7}"]
    spread = r.get("heldout_spread") or [None] * len(names)
    err = r.get("linear_rmse_over_std") or [None] * len(names)
    for n, a, b, c, sp, e in zip(names, r["linear_r2"], r["knn_error"], r["knn_error_random"], spread, err):
        flag = ""
        if sp is not None and sp < LOW_SPREAD:
            flag = f"  held-out spread {sp:.2f} of training's: R^2 not meaningful" + (
                f", RMS error {e:.2f} of the training std" if e is not None else "")
        lines.append(f"{n:<{w}} {a:7.3f} {b:9.4f} {c:9.4f} {b / max(c, 1e-12):7.3f}{flag}")
    lines.append(f"{'mean':<{w}} {r['linear_r2_mean']:7.3f}")
    if "nn_action_mse" in r:
        lines.append(f"1-NN action MSE {r['nn_action_mse']:.5f} (predicting the mean action: {r['mean_action_mse']:.5f})")
    lines.append(f"train frames {r['n_train_frames']}, held-out frames {r['n_test_frames']}")
    return "\n".join(lines)
