"""Policy training: the one loop over a policy's phases (:func:`fit`), and ``dynamo train-policy`` end to end
(:func:`train_policy`: features of a store -> fit -> a policy folder).

Each phase (VQ-BeT has two: the action VQ-VAE, then the prior) gets its own AdamW over its parameters, a linear
warmup of ``min(warmup_steps, steps // 10 + 1)`` steps and a cosine down to 0.1 x lr (``dynamo.utils.lr_factor``,
the schedule of the pretraining loop with ``floor=0.1``), gradient clipping at ``grad_clip``, and batches of random
windows drawn by a generator seeded with ``seed``. The optimiser is plain ``torch.optim.AdamW``, not the fused
``dynamo.utils.make_adamw``: the reference rows in :mod:`dynamo.policies` were measured with it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import torch

from dynamo.data.features import store_features
from dynamo.data.store import EpisodeStore, resolve_env
from dynamo.data.windows import PolicyWindows
from dynamo.errors import DynamoError
from dynamo.outputs import building, check_output, input_paths, output_lock
from dynamo.policies.base import Policy
from dynamo.policies.factory import make_policy, make_policy_config, preset_row
from dynamo.policies.pretrained import save_policy
from dynamo.utils import lr_factor, progress_bar, seed_everything, tensorboard_writer


def fit(policy: Policy, windows: PolicyWindows, log_dir: str | Path | None = None, progress: bool = True,
        log_every: int = 25) -> dict:
    """Train ``policy`` on ``windows``: each phase with AdamW, warmup + cosine schedule. Returns final logs.

    A non-finite loss stops training at once with a DynamoError (before that step's update), so that no NaN policy
    is ever saved or evaluated."""
    c = policy.config
    gen = torch.Generator().manual_seed(c.seed)
    torch.manual_seed(c.seed)
    policy.prepare(windows)
    total = c.total_steps(len(windows))
    writer = tensorboard_writer(log_dir)
    logs: dict = {}
    gstep = 0
    policy.train()
    try:
        for ph in policy.phases(total):
            if ph.steps <= 0 or not ph.params:
                continue
            if ph.before:
                ph.before()
            opt = torch.optim.AdamW(ph.params, lr=ph.lr, weight_decay=ph.weight_decay)
            warmup = min(c.warmup_steps, ph.steps // 10 + 1)
            sched = torch.optim.lr_scheduler.LambdaLR(
                opt, lambda step, n=ph.steps, w=warmup: lr_factor(step, n, w, floor=0.1))
            run = {}
            with progress_bar(ph.steps, f"{policy.name}:{ph.name}", enabled=progress, leave=False,
                              mininterval=1.0) as bar:
                for step in range(ph.steps):
                    idx = torch.randint(len(windows), (min(c.batch_size, len(windows)),), generator=gen)
                    batch = policy.normalize_batch(windows.batch(idx), train=True)
                    loss, parts = ph.loss_fn(batch)
                    if not math.isfinite(value := float(loss.detach())):
                        raise DynamoError(f"{policy.name}: the training loss is {value} at step {step + 1}/{ph.steps} "
                                          f"of phase {ph.name} (lr {ph.lr:g}); nothing was written: lower the lr or "
                                          "check the data")
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    # clipped to grad_clip when set; a finite loss can still give a NaN gradient, which would
                    # make every weight NaN in this update, and the last step's would be saved
                    gnorm = torch.nn.utils.clip_grad_norm_(ph.params, c.grad_clip or float("inf"))
                    if not math.isfinite(gn := float(gnorm)):
                        raise DynamoError(f"{policy.name}: the gradient norm is {gn} at step {step + 1}/{ph.steps} "
                                          f"of phase {ph.name} (the loss {value:g}); nothing was written: check "
                                          "the data")
                    opt.step()
                    sched.step()
                    if ph.after_step:
                        ph.after_step()
                    parts = {"loss": value, **parts}
                    run = {k: 0.9 * run.get(k, v) + 0.1 * v for k, v in parts.items()} if run else parts
                    gstep += 1
                    bar.update()
                    if step % log_every == 0 or step == ph.steps - 1:
                        bar.set_postfix(loss=f"{run['loss']:.4f}")
                        if writer:
                            for k, v in parts.items():
                                writer.add_scalar(f"{ph.name}/{k}", v, gstep)
                            writer.add_scalar(f"{ph.name}/lr", sched.get_last_lr()[0], gstep)
            logs.update({f"{ph.name}/{k}": v for k, v in run.items()})
    finally:
        if writer:
            writer.close()
    policy.eval()
    logs["steps"] = int(gstep)
    return logs


def train_policy(data, encoder: str, policy: str, out, env: str | None = None, overrides: dict | None = None,
                 device: str = "cpu", progress: bool = True, tensorboard: bool = True, preset: str | None = None) -> dict:
    """Features of ``data`` under ``encoder`` -> train ``policy`` (preset + overrides) -> write ``out``.

    ``env`` (default: the store's recorded ``env``, :func:`dynamo.data.store.resolve_env`; one that contradicts
    it is refused unless ``preset`` is named) is recorded in policy.json for the rollout harness. ``preset``
    names a row of the policy's PRESETS (Tables 11-13: pusht, blockpush, ...; ``none``: the generic defaults;
    default: the env's row, where the policy has one).

    ``out`` holds policy.safetensors, policy.json (config, encoder spec + hash, image size, env, training logs) and
    tb/ (TensorBoard). The folder is built beside ``out`` and moved into place at the end (see
    :mod:`dynamo.outputs`: ``out`` must be new, empty or an earlier train-policy output, and not inside ``data`` or
    the encoder's run; only the verb's own files in it are replaced). Returns the summary written into policy.json.
    """
    with output_lock(out, "train-policy"):      # one writer of ``out`` at a time (the command line holds it already)
        return _train_policy(data, encoder, policy, out, env, overrides, device, progress, tensorboard, preset)


def _train_policy(data, encoder, policy, out, env, overrides, device, progress, tensorboard, preset) -> dict:
    check_output(out, verb="train-policy", inputs=input_paths(data, encoder), overwrite=True)
    store = EpisodeStore(data)
    if not store.has_action:
        raise DynamoError(f"{data}: no data/action to imitate")
    overrides = dict(overrides or {})
    env, _ = resolve_env(store, env, preset)
    row, named = preset_row(env, preset)
    cfg = make_policy_config(policy, row, strict=named, **overrides)   # checked before encoding
    tasks, text = _tasks_for(cfg, store, data, policy)
    t0 = time.time()
    feats, info = store_features(store, encoder, proprio_dims=cfg.proprio_dims, device=device, progress=progress)
    t_feat = time.time() - t0
    actions = store.array("action")
    preset = row
    cfg.obs_dim, cfg.action_dim = int(feats.shape[1]), int(actions.shape[1])
    if hasattr(cfg, "n_views"):              # policies with a token per view (baku): the state is one "view"
        cfg.n_views = 1 if info.get("encoder") == "state" else int(store.n_views)
    seed_everything(cfg.seed)
    model = make_policy(policy, cfg)
    if text is not None:
        model.set_task_text(text)
    windows = PolicyWindows(feats, actions, store.episode_ends, cfg.obs_horizon, cfg.pred_horizon,
                            episode_tasks=None if tasks is None else tasks[0])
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
        if tasks is not None:                # what set_task / act(task=...) resolve against (dynamo.policies.tasks)
            summary.update(task_names=tasks[1], task_instructions=tasks[2])
        save_policy(model, tmp, summary)
    return summary


def _tasks_for(cfg, store, data, policy: str):
    """(the store's task table, instruction embeddings or None) for a task-conditioned policy, else (None, None);
    fills ``cfg.n_tasks`` (and ``task_text_dim``). A store without tasks is refused in one line."""
    if not getattr(cfg, "task_conditioned", False):
        return None, None
    from dynamo.policies.tasks import encode_instructions, store_tasks

    tasks = store_tasks(store)
    if tasks is None:
        raise DynamoError(f"{data}: the store has no tasks (meta/episode_tasks), which the task-conditioned {policy} "
                          "policy needs: import a multi-task dataset, or --set task_conditioned=false")
    cfg.n_tasks = len(tasks[1])
    text = None
    if getattr(cfg, "task_encoder", None):
        text = encode_instructions(cfg.task_encoder, tasks[2])                     # (n_tasks, d_text)
        cfg.task_text_dim = int(text.shape[1])
    return tasks, text
