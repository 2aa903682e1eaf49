"""One interface for the policy heads trained on frozen embeddings (VQ-BeT, Diffusion Policy, MLP, kNN).

Notation (per training window ending at step t of one episode):

    obs     o_{t-h+1..t}                    (B, h, D)      features: embeddings (+ proprioception), normalised
    action  a_{s..s+p-1} for each obs step s  (B, h, p, da)  the action chunk starting at every step of the window
    goal    g = feature of the episode's last frame   (B, D)   only for goal-conditioned policies

``h`` is the observation horizon (window), ``p`` the prediction horizon (chunk length). Windows never cross an
episode boundary: indices before the episode's first step repeat its first step, and indices past its last step
repeat its last action (Diffusion Policy's padding). A policy predicts the chunk a_{t..t+p-1} from the window ending
at t; at deployment the first ``action_horizon`` actions of each chunk are executed before the next query.

A policy is a ``PolicyConfig`` dataclass and a ``Policy`` module (LeRobot's configuration / modeling split);
``fit`` trains it, ``save_policy`` / ``load_model`` write and read it as safetensors + JSON (nothing pickled).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import torch
import torch.nn as nn

from dynamo.errors import DynamoError
from dynamo.policies.normalize import Normalizer
from dynamo.settings import one_line

WEIGHTS = "policy.safetensors"
CONFIG = "policy.json"

# policy name -> (module, class); imported lazily so `import dynamo.policies` stays light
POLICIES = {
    "vqbet": ("dynamo.policies.vqbet.modeling", "VQBeTPolicy"),
    "diffusion": ("dynamo.policies.diffusion.modeling", "DiffusionPolicy"),
    "mlp": ("dynamo.policies.mlp.modeling", "MLPPolicy"),
    "knn": ("dynamo.policies.knn.modeling", "KNNPolicy"),
}


@dataclass
class PolicyConfig:
    obs_dim: int = 0              # D: feature size (embedding V*E, + proprio_dims); filled from the data
    action_dim: int = 0           # da; filled from the data
    obs_horizon: int = 2          # h: observations seen per query (window size)
    pred_horizon: int = 8         # p: actions predicted per query, starting at the current step
    action_horizon: int = 8       # actions executed from each chunk before querying again (<= p)
    goal_conditioned: bool = False  # goal feature (episode's last frame) given as a prefix / extra input
    proprio_dims: int = 0         # > 0: the first k state dims (agent position for Push-T: 2) appended to the features
    input_noise: float = 0.0      # std of Gaussian noise on normalised observations during training
    batch_size: int = 256
    lr: float = 1e-4
    weight_decay: float = 0.0
    epochs: int = 100             # used when steps is None: steps = epochs * ceil(N / batch_size)
    steps: int | None = None
    warmup_steps: int = 100
    grad_clip: float = 1.0
    seed: int = 0

    def total_steps(self, n_windows: int) -> int:
        if self.steps is not None:
            return int(self.steps)
        return int(self.epochs) * max(1, math.ceil(n_windows / self.batch_size))

    # what each field allows beyond its type (dynamo.settings); subclasses add their own fields' rules
    RULES = {
        "obs_dim": ">= 0", "action_dim": ">= 0", "obs_horizon": ">= 1", "pred_horizon": ">= 1",
        "action_horizon": ">= 1", "proprio_dims": ">= 0", "input_noise": ">= 0", "batch_size": ">= 1", "lr": "> 0",
        "weight_decay": ">= 0", "epochs": ">= 1", "steps": ">= 1", "warmup_steps": ">= 0", "grad_clip": ">= 0",
        "seed": "[0, 4294967295]",
    }

    def validate(self) -> None:
        """The rules that tie fields together (each field's own are in RULES)."""
        if self.action_horizon > self.pred_horizon:
            raise DynamoError(f"policy setting action_horizon={self.action_horizon} is out of range; it takes an "
                              f"integer in [1, pred_horizon={self.pred_horizon}]")


def config_from_dict(cls, d: dict, where: str = "policy setting"):
    """``cls`` (a PolicyConfig) from a dict of fields, each checked by the one settings validator (dynamo.settings)."""
    from dynamo.settings import make_checked

    return make_checked(cls, d, where)


# ---- data ------------------------------------------------------------------------------------------------------
class PolicyWindows:
    """Training windows over per-step features and actions, inside episodes (see module doc)."""

    def __init__(self, feats: np.ndarray, actions: np.ndarray, episode_ends: np.ndarray, obs_horizon: int,
                 pred_horizon: int):
        feats = np.asarray(feats, dtype=np.float32)
        actions = np.asarray(actions, dtype=np.float32)
        ends = np.asarray(episode_ends, dtype=np.int64)
        n = int(ends[-1]) if len(ends) else 0
        if n == 0 or len(feats) < n or len(actions) < n:
            raise DynamoError(f"policy data: need features and actions for {n} steps, got {len(feats)} and {len(actions)}")
        for what, arr in (("actions", actions[:n]), ("features", feats[:n])):
            bad = ~np.isfinite(arr).all(axis=1)
            if bad.any():
                raise DynamoError(f"policy data: the {what} of {int(bad.sum())} step(s) hold NaN or inf (the first at step "
                                  f"{int(np.argmax(bad))}); a policy trained on them would predict NaN")
        self.feats = torch.from_numpy(feats[:n].copy())          # (N, D)
        self.actions = torch.from_numpy(actions[:n].copy())      # (N, da)
        self.episode_ends = ends
        starts = np.concatenate([[0], ends[:-1]])
        ep = np.repeat(np.arange(len(ends)), ends - starts)      # (N,) episode of each step
        lo, hi = starts[ep], ends[ep] - 1                         # first / last step of that episode
        t = np.arange(n)
        h, p = obs_horizon, pred_horizon
        s = np.clip(t[:, None] + np.arange(-h + 1, 1)[None], lo[:, None], None)             # (N, h) obs steps
        a = np.minimum(s[:, :, None] + np.arange(p)[None, None], hi[:, None, None])          # (N, h, p) action steps
        self.obs_idx = torch.from_numpy(s)
        self.act_idx = torch.from_numpy(a)
        self.goal_idx = torch.from_numpy(hi)
        self.step_idx = torch.from_numpy(t)

    def __len__(self) -> int:
        return len(self.obs_idx)

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "obs": self.feats[self.obs_idx[idx]],          # (B, h, D)
            "action": self.actions[self.act_idx[idx]],     # (B, h, p, da)
            "goal": self.feats[self.goal_idx[idx]],        # (B, D)
        }


# ---- model -----------------------------------------------------------------------------------------------------
@dataclass
class Phase:
    """One stage of training: its own optimiser over ``params`` for ``steps`` steps of ``loss_fn(batch)``."""

    name: str
    steps: int
    params: list
    loss_fn: Callable[[dict], tuple[torch.Tensor, dict]]
    lr: float
    weight_decay: float = 0.0
    before: Callable[[], None] | None = None   # called once when the phase starts
    after_step: Callable[[], None] | None = None


class Policy(nn.Module):
    """Base: normalisers, the normalised-window hooks subclasses fill, and action-chunk prediction."""

    name = "base"
    config_class = PolicyConfig

    def __init__(self, config: PolicyConfig):
        super().__init__()
        config.validate()
        if config.obs_dim <= 0 or config.action_dim <= 0:
            raise DynamoError(f"{self.name}: obs_dim and action_dim must be set from the data (got {config.obs_dim}, {config.action_dim})")
        self.config = config
        self.obs_norm = Normalizer(config.obs_dim)
        self.action_norm = Normalizer(config.action_dim)

    # -- statistics and data
    def prepare(self, windows: PolicyWindows) -> None:
        """Called once before training: normalisation statistics from the training data (kNN also stores it)."""
        self.obs_norm.load_state_dict(Normalizer.zscore(windows.feats.numpy()).state_dict())
        self.action_norm.load_state_dict(Normalizer.minmax(windows.actions.numpy()).state_dict())

    def normalize_batch(self, batch: dict, train: bool) -> dict:
        obs = self.obs_norm(batch["obs"])
        goal = self.obs_norm(batch["goal"])
        if train and self.config.input_noise > 0:
            obs = obs + self.config.input_noise * torch.randn_like(obs)
            goal = goal + self.config.input_noise * torch.randn_like(goal)
        return {"obs": obs, "goal": goal, "action": self.action_norm(batch["action"])}

    # -- training
    def compute_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """batch normalised (see module doc) -> (scalar loss, {name: float} logs)."""
        raise NotImplementedError

    def phases(self, total_steps: int) -> list[Phase]:
        c = self.config
        return [Phase("train", total_steps, [p for p in self.parameters() if p.requires_grad], self.compute_loss, c.lr, c.weight_decay)]

    # -- inference
    def predict_chunk(self, obs: torch.Tensor, goal: torch.Tensor | None) -> torch.Tensor:
        """Normalised obs (B, h, D) [+ goal (B, D)] -> normalised action chunk (B, p, da)."""
        raise NotImplementedError

    @torch.no_grad()
    def act_chunk(self, obs: torch.Tensor, goal: torch.Tensor | None = None) -> torch.Tensor:
        """Raw features (B, h, D) [+ raw goal (B, D)] -> raw action chunk (B, p, da)."""
        was = self.training
        self.eval()
        g = self.obs_norm(goal) if goal is not None else None
        if self.config.goal_conditioned and g is None:
            raise DynamoError(f"{self.name}: this policy is goal-conditioned; give it a goal observation (set_goal)")
        out = self.action_norm.unnormalize(self.predict_chunk(self.obs_norm(obs), g))
        self.train(was)
        return out


def policy_class(name: str) -> type[Policy]:
    if name not in POLICIES:
        raise DynamoError(f"unknown policy {name!r}; known: {', '.join(POLICIES)}")
    mod, cls = POLICIES[name]
    return getattr(importlib.import_module(mod), cls)


def make_policy(name: str, config: PolicyConfig) -> Policy:
    return policy_class(name)(config)


def make_policy_config(name: str, env: str | None = None, strict: bool = False, **overrides) -> PolicyConfig:
    """The policy's config with the env's preset (Tables 11-13) and then ``overrides`` applied.

    An env without a preset gets the defaults, unless ``strict`` (a preset asked for by name)."""
    cls = policy_class(name).config_class
    mod = importlib.import_module(cls.__module__)
    presets = getattr(mod, "PRESETS", {})
    d = {}
    if env is not None:
        if strict and env not in presets:
            raise DynamoError(f"{name}: no preset {env!r}; known: {', '.join(presets) or '(none)'}")
        d.update(presets.get(env, {}))
    d.update({k: v for k, v in overrides.items() if v is not None})
    return config_from_dict(cls, d, f"{name} setting")


# ---- training --------------------------------------------------------------------------------------------------
def _lr_lambda(warmup: int, total: int):
    def f(step):
        if step < warmup:
            return (step + 1) / warmup
        prog = (step - warmup) / max(1, total - warmup)
        return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, prog)))  # cosine down to 0.1 x lr
    return f


def fit(policy: Policy, windows: PolicyWindows, log_dir: str | Path | None = None, progress: bool = True,
        log_every: int = 25) -> dict:
    """Train ``policy`` on ``windows``: each phase with AdamW, warmup + cosine schedule. Returns final logs.

    A non-finite loss stops training at once with a DynamoError (before that step's update), so that no NaN policy
    is ever saved or evaluated."""
    from tqdm.auto import tqdm

    c = policy.config
    gen = torch.Generator().manual_seed(c.seed)
    torch.manual_seed(c.seed)
    policy.prepare(windows)
    total = c.total_steps(len(windows))
    writer = None
    if log_dir is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(log_dir))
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
            sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(min(c.warmup_steps, ph.steps // 10 + 1), ph.steps))
            bar = tqdm(range(ph.steps), desc=f"{policy.name}:{ph.name}", disable=not progress, leave=False,
                       mininterval=1.0)
            run = {}
            for step in bar:
                idx = torch.randint(len(windows), (min(c.batch_size, len(windows)),), generator=gen)
                batch = policy.normalize_batch(windows.batch(idx), train=True)
                loss, parts = ph.loss_fn(batch)
                if not math.isfinite(value := float(loss.detach())):
                    raise DynamoError(f"{policy.name}: the training loss is {value} at step {step + 1}/{ph.steps} of "
                                      f"phase {ph.name} (lr {ph.lr:g}); nothing was written: lower the lr or check "
                                      "the data")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if c.grad_clip:
                    torch.nn.utils.clip_grad_norm_(ph.params, c.grad_clip)
                opt.step()
                sched.step()
                if ph.after_step:
                    ph.after_step()
                parts = {"loss": value, **parts}
                run = {k: 0.9 * run.get(k, v) + 0.1 * v for k, v in parts.items()} if run else parts
                gstep += 1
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


# ---- save / load -----------------------------------------------------------------------------------------------
def save_policy(policy: Policy, out: str | Path, meta: dict | None = None) -> None:
    """``out``/policy.safetensors + ``out``/policy.json ({"policy", "config", **meta}); each file atomic."""
    from safetensors.torch import save_file

    from dynamo.utils import atomic_path, write_json

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sd = {k: v.detach().cpu().contiguous().clone() for k, v in policy.state_dict().items()}
    with atomic_path(out / WEIGHTS) as tmp:
        save_file(sd, str(tmp))
    write_json(out / CONFIG, {"policy": policy.name, "config": dataclasses.asdict(policy.config), **(meta or {})})


def read_policy_json(path: str | Path) -> dict:
    p = Path(path) / CONFIG
    if not p.is_file():
        raise DynamoError(f"{path}: not a policy folder (no {CONFIG})")
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise DynamoError(f"{p}: corrupt JSON ({e})") from None


def load_model(path: str | Path) -> tuple[Policy, dict]:
    """(policy module in eval mode, the policy.json dict) from a folder written by ``save_policy``."""
    from safetensors.torch import load_file

    meta = read_policy_json(path)
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise DynamoError(f"{Path(path) / CONFIG}: not a policy config (no \"config\" object)")
    cls = policy_class(meta.get("policy", "?"))
    policy = cls(config_from_dict(cls.config_class, meta["config"], f"{Path(path) / CONFIG}: policy setting"))
    w = Path(path) / WEIGHTS
    if not w.is_file():
        raise DynamoError(f"{path}: no {WEIGHTS}")
    try:
        sd = load_file(str(w))
        policy.load_weights(sd) if hasattr(policy, "load_weights") else policy.load_state_dict(sd)
    except DynamoError:
        raise
    except Exception as e:   # a truncated or foreign file: safetensors' or torch's error, on one line
        raise DynamoError(f"{w}: cannot load the policy weights ({one_line(e)})") from None
    return policy.eval(), meta


def count_params(params: Iterable[torch.Tensor]) -> int:
    return sum(p.numel() for p in params)
