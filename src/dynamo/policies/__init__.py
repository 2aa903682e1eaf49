"""Policy heads on frozen embeddings: VQ-BeT, Diffusion Policy, MLP with action chunking, kNN (VINN).

- :mod:`dynamo.policies.base` — the shared interface (config, windows, training loop, save/load)
- :mod:`dynamo.data.features` — embedding cache beside the dataset (``--encoder state``: ground-truth state)
- :mod:`dynamo.policies.deploy` — ``load_policy(dir)``: encoder + head + history + action queue
- one folder per policy with ``configuration.py`` (dataclass + per-env presets) and ``modeling.py``

:func:`train_policy` is what ``dynamo train-policy`` runs.

Reference row, Push-T with ``--encoder state`` (140 scripted-expert demos at 64 px, ``--preset pusht-state``,
1 CPU thread, 50 evaluation episodes, mean final coverage / success): kNN 1-NN with 12-action chunks 0.65 / 60%
(no training); MLP 16k steps (4 min) 0.62 / 32%; VQ-BeT 6k prior steps (7.5 min) 0.54 / 16%; Diffusion Policy
(2-layer, 2k steps, 10 DDPM inference steps) 0.06 / 0%. The parametric heads were still improving with steps
(MLP 4k -> 0.31, 8k -> 0.56, 16k -> 0.62): these are CPU budgets, far below the paper's (thousands of epochs).
"""

from __future__ import annotations

from pathlib import Path

from dynamo.policies.base import POLICIES, fit, load_model, make_policy_config, make_policy, save_policy  # noqa: F401


def train_policy(data, encoder: str, policy: str, out, env: str | None = None, overrides: dict | None = None,
                 device: str = "cpu", progress: bool = True, tensorboard: bool = True, preset: str | None = None) -> dict:
    """Features of ``data`` under ``encoder`` -> train ``policy`` (preset + overrides) -> write ``out``.

    ``preset`` names a row of the policy's PRESETS (Tables 11-13: pusht, blockpush, ...; default: ``env``);
    ``env`` is recorded in policy.json for the rollout harness.

    ``out`` holds policy.safetensors, policy.json (config, encoder spec + hash, image size, env, training logs) and
    tb/ (TensorBoard). The folder is built beside ``out`` and moved into place at the end (see
    :mod:`dynamo.outputs`: ``out`` must be new, empty or an earlier train-policy output, and not inside ``data`` or
    the encoder's run; only the verb's own files in it are replaced). Returns the summary written into policy.json.
    """
    import time

    from dynamo.errors import DynamoError
    from dynamo.data.store import EpisodeStore
    from dynamo.policies.base import PolicyWindows
    from dynamo.data.features import store_features
    from dynamo.outputs import building, check_output, input_paths
    from dynamo.utils import seed_everything

    check_output(out, verb="train-policy", inputs=input_paths(data, encoder), overwrite=True)
    store = EpisodeStore(data)
    if not store.has_action:
        raise DynamoError(f"{data}: no data/action to imitate")
    overrides = dict(overrides or {})
    cfg = make_policy_config(policy, preset or env, strict=preset is not None, **overrides)   # checked before encoding
    proprio = cfg.proprio_dims
    t0 = time.time()
    feats, info = store_features(store, encoder, proprio_dims=proprio, device=device, progress=progress)
    t_feat = time.time() - t0
    actions = store.array("action")
    preset = preset or env
    cfg.obs_dim, cfg.action_dim = int(feats.shape[1]), int(actions.shape[1])
    seed_everything(cfg.seed)
    model = make_policy(policy, cfg)
    windows = PolicyWindows(feats, actions, store.episode_ends, cfg.obs_horizon, cfg.pred_horizon)
    out = Path(out)
    with building(out, "train-policy") as tmp:
        t1 = time.time()
        logs = fit(model, windows, log_dir=(tmp / "tb") if tensorboard else None, progress=progress)
        summary = {
            **info, "env": env, "preset": preset, "data": str(Path(data).resolve()), "n_episodes": store.n_episodes,
            "n_steps": store.n_steps, "cameras": store.attrs.get("cameras") or list(store.views),
            "train_seconds": round(time.time() - t1, 2),
            "feature_seconds": round(t_feat, 2), "logs": {k: (v if isinstance(v, int) else float(v)) for k, v in logs.items()},
        }
        save_policy(model, tmp, summary)
    return summary
