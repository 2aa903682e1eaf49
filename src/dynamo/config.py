"""Pretraining configuration and the paper's presets (appendix B.1, Tables 7-10), selected by name.

A preset is a dict of overrides on :class:`PretrainConfig`; any field can be overridden again from the
command line (``dynamo pretrain --preset pusht --set z_dim=16 --set lr=3e-4``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

from dynamo.errors import DynamoError
from dynamo.settings import Rule


def _methods() -> tuple:
    from dynamo.ssl import OBJECTIVES

    return tuple(OBJECTIVES)


def _archs() -> tuple:
    from dynamo.encoders.resnet import ARCHS
    from dynamo.encoders.vit import VIT_ARCHS

    return (*ARCHS, *VIT_ARCHS)


TRANSFORMER_METHODS = ("dynamo", "dynamo_gt", "inverse_gt", "rpt")   # the methods that build n_layer/n_head/n_embd
LARS_METHODS = ("byol", "byol_t", "moco")                              # the methods whose optimizer may be lars


@dataclass
class PretrainConfig:
    # --- what is trained
    method: str = "dynamo"            # dynamo | byol | byol_t | moco | tcn_sv | tcn_mv | mae | rpt | inverse_gt | dynamo_gt
    preset: str = "pusht"
    arch: str = "resnet18"            # encoder f: resnet18 | small_cnn | vit_* (MAE)
    arch_kwargs: dict = field(default_factory=dict)
    init: str = "random"              # random | imagenet | imagenet:PATH (fine-tuning, Table 4)
    method_kwargs: dict = field(default_factory=dict)  # a baseline's own options (its module's *Options dataclass)

    # --- DynaMo (section 3.1, Table 7)
    obs_context: int = 5              # h: frames per window
    target: str = "simsiam"           # simsiam (stop-gradient) | ema (momentum target encoder)
    ema_beta: float = 0.99            # beta_0 of the MoCo-v3 cosine schedule (rises to 1)
    fd_dropout: float = 0.0           # forward-dynamics dropout
    z_dim: int = 8                    # transition latent dim m << d
    n_layer: int = 6                  # inverse and forward dynamics transformers (nanoGPT)
    n_head: int = 6
    n_embd: int = 120
    cov_coef: float = 0.04            # lambda
    cov_norm: str = "offdiag_mean"    # offdiag_mean: mean of C_ij^2 over the d(d-1) off-diagonal entries (the public
                                      # implementation that produced the paper's numbers) | paper: (1/d) sum_{i!=j} C_ij^2
                                      # (Eq. 1 as printed, VICReg's; 511x stronger at d = 512, collapses directions)
    cov_views: str = "joint"          # joint: one Cov over the frames of all views (public code) | per_view: mean over views
    segment_len: int | None = None    # L: frames per sample, each encoded once; its L - h + 1 windows all train
                                      # (None: L = obs_context, one window per sample). batch_size counts windows.
    dyn_center: bool = False          # not in the paper: centre s^ and s* on the batch mean of sg(s*) before the cosine
                                      # (removes the shared-offset shortcut that collapses directions at small budgets)

    # --- ablations (Table 5)
    no_forward: bool = False          # predict s*_{t} from z_{t} only (same-step target)
    no_inverse: bool = False          # forward dynamics sees s only, no transition latent
    no_bottleneck: bool = False       # dim z := dim s
    no_stopgrad: bool = False         # target s*_t := s_t with gradient (collapses)
    # short context = obs_context 2; no cov. reg. = cov_coef 0

    # --- optimisation (Tables 8, 10)
    optimizer: str = "adamw"
    lr: float = 1e-4
    weight_decay: float = 0.0
    betas: tuple = (0.9, 0.999)
    grad_clip: float = 0.1
    batch_size: int = 64
    epochs: float = 40
    steps: int | None = None          # if set, overrides epochs
    warmup_epochs: float = 5
    schedule: str = "cosine"          # cosine (with warmup) | constant

    # --- run mechanics
    seed: int = 0
    val_fraction: float = 0.1         # held-out episodes (never trained on; probes use them)
    bf16: str = "auto"                # auto (a GPU with bf16; a CPU with bf16 from 64 px) | on | off
    channels_last: bool = False
    compile: bool = False             # torch.compile the encoder (in place; pays on a GPU over a long run)
    ckpt_every: int = 500             # steps
    log_every: int = 10
    num_workers: int = 0              # loader processes
    collapse_std: float = 1e-3        # warn when mean per-dim embedding std falls below this
    collapse_dir_std: float = 0.05    # ... or when the spread of embedding directions (embed_dir_std) does

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d

    # what each field allows beyond its type (dynamo.settings: a range, the allowed values, or a Rule)
    RULES = {
        "method": _methods, "arch": _archs, "target": ("simsiam", "ema"), "ema_beta": "[0, 1]",
        "fd_dropout": "[0, 1)", "z_dim": ">= 1", "n_layer": ">= 1", "n_head": ">= 1", "n_embd": ">= 1",
        "obs_context": ">= 1", "cov_coef": ">= 0", "cov_norm": ("offdiag_mean", "paper"),
        "cov_views": ("joint", "per_view"), "segment_len": ">= 1",
        "optimizer": ("adamw", "lars"), "lr": "> 0", "weight_decay": ">= 0", "grad_clip": ">= 0",
        "betas": Rule(range="[0, 1)", length=2), "batch_size": ">= 1", "epochs": "> 0", "steps": ">= 1",
        "warmup_epochs": ">= 0", "schedule": ("cosine", "constant"), "seed": "[0, 4294967295]",
        "val_fraction": "[0, 1)", "bf16": ("auto", "on", "off"), "ckpt_every": ">= 1", "log_every": ">= 1",
        "num_workers": ">= 0", "collapse_std": ">= 0", "collapse_dir_std": ">= 0",
    }

    def validate(self) -> None:
        """The rules that tie fields together (each field's own are in RULES)."""
        if self.obs_context < 2 and self.method.startswith("dynamo"):
            raise DynamoError("obs_context must be >= 2: the dynamics objective needs at least two frames")
        if self.segment_len is not None and self.segment_len < self.obs_context:
            raise DynamoError(f"segment_len must be an integer >= obs_context ({self.obs_context}), "
                              f"got {self.segment_len!r}")
        if self.method in TRANSFORMER_METHODS and self.n_embd % self.n_head:
            raise DynamoError(f"n_embd={self.n_embd} must be a multiple of n_head={self.n_head} "
                              f"(the {self.method} transformers)")
        if self.optimizer == "lars" and self.method not in LARS_METHODS:
            raise DynamoError(f"optimizer=lars is for {', '.join(LARS_METHODS)} only; {self.method} trains with adamw")

    @classmethod
    def from_dict(cls, d: dict) -> "PretrainConfig":
        """A config from a dict of fields, each checked by the one settings validator (dynamo.settings)."""
        from dynamo.settings import make_checked

        return make_checked(cls, d, "pretrain setting")


_SIMSIAM = dict(target="simsiam")
_EMA = dict(target="ema", ema_beta=0.99)
_T_6 = dict(n_layer=6, n_head=6, n_embd=120)
_T_4 = dict(n_layer=4, n_head=4, n_embd=72)

# Table 7 + Table 8 (random init). LIBERO uses a constant LR schedule; the others cosine with 5 warmup epochs.
PRESETS: dict[str, dict] = {
    "kitchen": dict(obs_context=2, **_SIMSIAM, fd_dropout=0.0, z_dim=64, **_T_6),
    "blockpush": dict(obs_context=5, **_EMA, fd_dropout=0.3, z_dim=16, **_T_4),
    "pusht": dict(obs_context=5, **_SIMSIAM, fd_dropout=0.0, z_dim=8, **_T_6),
    "libero": dict(obs_context=5, **_SIMSIAM, fd_dropout=0.0, z_dim=32, schedule="constant", **_T_6),
    "xarm_kitchen": dict(obs_context=5, **_EMA, fd_dropout=0.0, z_dim=64, **_T_6),
}
# Table 9 + Table 10 (fine-tuning from ImageNet): lr 1e-5, no forward-dynamics dropout, cosine for all.
_FT = dict(lr=1e-5, fd_dropout=0.0, schedule="cosine")
PRESETS.update({
    "kitchen_ft": dict(PRESETS["kitchen"], **_FT),
    "blockpush_ft": dict(PRESETS["blockpush"], **_FT),
    "pusht_ft": dict(PRESETS["pusht"], **_FT),
    "libero_ft": dict(PRESETS["libero"], **dict(_FT, target="ema", ema_beta=0.99)),
    "allegro_ft": dict(obs_context=5, **_SIMSIAM, z_dim=32, **_T_6, **_FT),
})
# CPU-sized preset for the embedded toy world: the paper's Push-T values (ResNet18, SimSiam, z = 8, 6/6/120
# transformers, lr 1e-4, clip 0.1, lambda 0.04, the public covariance term) at a budget that fits the 10-minute
# quickstart on 2 cores (500 steps of 16 windows x 5 frames, 40k frames). Before issue 11 it also switched on
# dyn_center (the paper's printed covariance term collapsed directions); with the public term it is not needed: on
# toy_fixed_arm an MLP on DynaMo's embeddings succeeds in 0.54 of 50 episodes without it, 0.52 with it (random init 0.38).
PRESETS["toy"] = dict(PRESETS["pusht"], steps=500, batch_size=16, ckpt_every=100)

ABLATIONS: dict[str, dict] = {
    "full": {},
    "no_forward": dict(no_forward=True),
    "no_inverse": dict(no_inverse=True),
    "no_bottleneck": dict(no_bottleneck=True),
    "no_cov": dict(cov_coef=0.0),
    "no_stopgrad": dict(no_stopgrad=True, target="simsiam"),
    "short_context": dict(obs_context=2),
}


def parse_value(text: str):
    """A --set value: JSON when it parses (numbers, true/false, lists), else the raw string."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_sets(items) -> dict:
    """--set KEY=VALUE items (repeatable) -> {KEY: parsed VALUE} (see :func:`parse_value`)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise DynamoError(f"--set {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def make_config(preset: str = "pusht", overrides: dict | None = None, ablation: str | None = None,
                method_defaults: bool = False) -> PretrainConfig:
    """The preset (an env's Tables 7-10 row), then the ablation (Table 5), then with ``method_defaults`` the
    baseline's own settings (``DEFAULTS`` of its ``dynamo.ssl`` module: BYOL's LARS, batch and epochs...), then
    ``overrides``. ``dynamo pretrain`` and ``dynamo reproduce`` pass ``method_defaults=True``."""
    if preset not in PRESETS:
        raise DynamoError(f"unknown preset {preset!r}; known: {', '.join(sorted(PRESETS))}")
    d = dict(PRESETS[preset], preset=preset)
    if ablation:
        if ablation not in ABLATIONS:
            raise DynamoError(f"unknown ablation {ablation!r}; known: {', '.join(ABLATIONS)}")
        d.update(ABLATIONS[ablation])
    method = (overrides or {}).get("method", d.get("method", "dynamo"))
    if method_defaults and method != "dynamo":
        from dynamo.ssl import objective_module

        d.update(getattr(objective_module(method), "DEFAULTS", {}))
    d.update(overrides or {})
    return PretrainConfig.from_dict(d)
