"""The paper's comparison tables as data: rows (representations / ablations), columns (envs / policy classes), the
paper's numbers, and the budgets of each scale. The runner that fills them is :mod:`dynamo.experiments.reproduce`.

    Table 1  frozen representations x envs, VQ-BeT (mini: the MINI_BUDGETS policy)   absolute metric
    Table 3  frozen representations x policy classes, Push-T                          absolute metric
    Table 4  ImageNet / DynaMo random init / DynaMo fine-tuned from ImageNet x envs    absolute metric
    Table 5  DynaMo ablations x envs                                                  relative to full DynaMo
    Table 6  ground-truth-action variants x envs                                      relative to full DynaMo

Budgets. ``--scale paper`` is the paper's setting (224 px; DynaMo 40 epochs, BYOL / MoCo 200, MAE 400 from each
method's ``DEFAULTS``; VQ-BeT / Diffusion / MLP epochs of Tables 11-13; 100 rollouts) and needs a GPU.
``--scale mini`` fits a 2-core CPU: every self-supervised method's online encoder sees the same number of images,

    pretrain_images = steps x batch x images per sample x views,

where images per sample is what the online encoder takes from each batch element (as in
benchmarks/baselines_throughput.py): the window for DynaMo, RPT and the ground-truth-action variants (5 frames),
2 augmented views for BYOL, BYOL-T and MoCo-v3, 3 for TCN (anchor, positive, negative), 1 for MAE. The batch is
``frames_per_step // (images per sample x views)`` (DynaMo 12 windows x 5; BYOL / MoCo 30 x 2; TCN 20 x 3; MAE 60)
and ``steps = ceil(pretrain_images / (batch x images per sample x views))``, so every method also takes about the
same number of optimiser steps. EMA target encoders (BYOL, MoCo) run on top, without gradients.

Calibration of :data:`MINI_BUDGETS` (2 cores, 64 px, measured in the Table 1 run of issue 5): collecting 100 Push-T
demos takes 72 s; a pretraining of 18,000 encoder images 3-5 min (ResNet18, bf16; BYOL / MoCo pay for their EMA
target and augmentations); a probe 25 s; an MLP policy of 2,000 steps about 1 min; 10 Push-T rollouts of 300 steps
about 1 min with 2 workers. A Table 1 cell is so about 7 min, and the 10 rows this machine can fill (no weights
files; the state row costs seconds) took 70 min with ``--share-pretraining`` and 3 seeds (``--policy knn``: 25 min
more); 3 pretraining seeds would take about 2.5 h. Table 5 on toy_robot, 1 seed: 34 min.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

from dynamo.errors import DynamoError

# ---- environments ---------------------------------------------------------------------------------------------
# the toy worlds (dynamo.envs.toy): "toy" has a large arm swinging on its own (a distractor), "toy_robot" makes that
# arm the agent's own link, moved by the actions (the paper's premise, as in Block Pushing; the quickstart's world)
TOY_WORLDS = ("toy", "toy_robot")
ENV_METRIC = {"pusht": "final_coverage_mean", "blockpush": "blocks_in_target_mean", "kitchen": "tasks_completed_mean",
              "libero_goal": "success_rate", **{w: "success_rate" for w in TOY_WORLDS}}
METRIC_LABEL = {"pusht": "final coverage (/1)", "blockpush": "blocks in target (/2)",
                "kitchen": "tasks completed (/4)", "libero_goal": "success rate (/1)", **{w: "success rate (/1)" for w in TOY_WORLDS}}
PRETRAIN_PRESET = {"pusht": "pusht", "blockpush": "blockpush", "kitchen": "kitchen", "libero_goal": "libero", **{w: "toy" for w in TOY_WORLDS}}
# policy hyperparameter rows (each policy's PRESETS): "pusht" is the CPU budget a new user gets by default,
# "pusht-paper" the paper's Tables 11-13 (what --scale paper runs)
POLICY_PRESET = {"pusht": "pusht", "blockpush": "blockpush", "kitchen": None, "libero_goal": None, **{w: None for w in TOY_WORLDS}}
PAPER_POLICY_PRESET = dict(POLICY_PRESET, pusht="pusht-paper", blockpush="blockpush-paper", kitchen="kitchen-paper",
                           libero_goal="libero")  # Table 11 rows
ACTION_DIM = {"pusht": 2, "blockpush": 2, "kitchen": 9, "libero_goal": 7, **{w: 2 for w in TOY_WORLDS}}
# proprioception: the first state dims (agent / effector x, y; the Franka's 7 joints and 2 fingers; LIBERO: the
# end-effector pose, fingers and joints)
PROPRIO_DIMS = {"pusht": 2, "blockpush": 2, "kitchen": 9, "libero_goal": 16, **{w: 2 for w in TOY_WORLDS}}
BLOCK_DIMS = {"pusht": [2, 3], "blockpush": [2, 3, 5, 6],                    # state dims of the task's object(s):
              "kitchen": list(range(9, 26)),                                 # kitchen: the appliances' joints, kettle x y z
              "libero_goal": list(range(16, 48)),                            # LIBERO: the 4 objects' poses, drawers, knob
              **{w: [2, 3] for w in TOY_WORLDS}}
# multi-goal envs: their policies are goal-conditioned (the goal: a demonstration's last frame) and evaluated per goal
GOAL_CONDITIONED = ("libero_goal",)
PAPER_ENVS = {"kitchen": "Franka Kitchen", "blockpush": "Block Pushing", "pusht": "Push-T", "libero_goal": "LIBERO Goal"}

WEIGHTS = ("imagenet", "r3m", "vc1", "mvp")   # pretrained rows (dynamo.encoders.pretrained.PUBLISHED: where each file is)


# ---- rows -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rep:
    """One row: how its representation is obtained."""

    name: str                      # row key (``--methods``)
    label: str                     # as printed in the paper
    kind: str                      # random | weights (a published file) | ssl (pretrained here on the demos) | state
    method: str = "dynamo"         # PretrainConfig.method for kind == ssl
    ablation: str | None = None    # dynamo.config.ABLATIONS key
    weights: str | None = None     # kind == weights: which file (imagenet | r3m | vc1 | mvp); ssl: init from it
    min_views: int = 1             # TCN-MV needs several cameras
    overrides: tuple = ()          # (field, value) pairs of PretrainConfig set for this row only


REPS: dict[str, Rep] = {r.name: r for r in [
    Rep("random", "Random", "random"),
    Rep("imagenet", "ImageNet", "weights", weights="imagenet"),
    Rep("r3m", "R3M", "weights", weights="r3m"),
    Rep("vc1", "VC-1", "weights", weights="vc1"),
    Rep("mvp", "MVP", "weights", weights="mvp"),
    Rep("byol", "BYOL", "ssl", "byol"),
    Rep("byol_t", "BYOL-T", "ssl", "byol_t"),
    Rep("moco", "MoCo-v3", "ssl", "moco"),
    Rep("rpt", "RPT", "ssl", "rpt"),
    Rep("tcn_mv", "TCN-MV", "ssl", "tcn_mv", min_views=2),
    Rep("tcn_sv", "TCN-SV", "ssl", "tcn_sv"),
    Rep("mae", "MAE", "ssl", "mae"),
    Rep("dynamo", "DynaMo", "ssl", "dynamo"),
    # not in the paper: DynaMo with ŝ and s* centred on the targets' batch mean (docs/findings.md), beside the
    # faithful row so that the effect of the one switch is measured on the same data and budget
    Rep("dynamo_center", "DynaMo + dyn_center (not in the paper)", "ssl", "dynamo", overrides=(("dyn_center", True),)),
    # not in the paper: the same policy on the simulator's ground-truth state, what the policy recipe reaches at this
    # budget when the representation is perfect (no probe: the state reads itself)
    Rep("state", "Ground-truth state (not in the paper)", "state"),
    # Table 4
    Rep("dynamo_ft", "DynaMo (ImageNet fine-tuned)", "ssl", "dynamo", weights="imagenet"),
    # Table 5
    Rep("no_forward", "No forward", "ssl", "dynamo", "no_forward"),
    Rep("no_inverse", "No inverse", "ssl", "dynamo", "no_inverse"),
    Rep("no_bottleneck", "No bottleneck", "ssl", "dynamo", "no_bottleneck"),
    Rep("no_cov", "No cov. reg.", "ssl", "dynamo", "no_cov"),
    Rep("no_stopgrad", "No stop grad.", "ssl", "dynamo", "no_stopgrad"),
    Rep("short_context", "Short context", "ssl", "dynamo", "short_context"),
    # Table 6
    Rep("inverse_gt", "Inverse dynamics only", "ssl", "inverse_gt"),
    Rep("dynamo_gt", "DynaMo + action labels", "ssl", "dynamo_gt"),
]}


# ---- tables ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Table:
    number: int
    title: str
    rows: tuple[str, ...]
    columns: str                                  # envs | policies
    paper: dict = field(default_factory=dict)     # row -> paper column (env or policy) -> number
    relative_to: str | None = None                # rows reported as % of this row (Tables 5, 6)
    default_envs: tuple[str, ...] = ("pusht",)


_T1_ROWS = ("random", "imagenet", "r3m", "vc1", "mvp", "byol", "byol_t", "moco", "rpt", "tcn_mv", "tcn_sv", "mae",
            "dynamo", "dynamo_center", "state")


def _cols(keys, *rows):
    return {r[0]: {k: v for k, v in zip(keys, r[1:]) if v is not None} for r in rows}


_ENV4 = ("kitchen", "blockpush", "pusht", "libero_goal")
TABLES: dict[int, Table] = {
    1: Table(1, "Downstream policy performance on frozen representations", _T1_ROWS, "envs", _cols(
        _ENV4,
        ("random", 3.32, 0.07, 0.07, 0.80), ("imagenet", 3.01, 0.12, 0.41, 0.93), ("r3m", 2.84, 0.11, 0.49, 0.89),
        ("vc1", 2.63, 0.05, 0.38, 0.91), ("mvp", 2.31, 0.00, 0.20, 0.88), ("byol", 3.75, 0.09, 0.23, 0.28),
        ("byol_t", 3.33, 0.16, 0.34, 0.28), ("moco", 3.28, 0.03, 0.57, 0.70), ("rpt", 3.54, 0.52, 0.56, 0.17),
        ("tcn_mv", None, 0.07, None, 0.69), ("tcn_sv", 2.41, 0.07, 0.07, 0.76), ("mae", 2.70, 0.00, 0.07, 0.59),
        ("dynamo", 3.64, 0.65, 0.66, 0.93))),
    3: Table(3, "Policy classes on frozen representations, Push-T final coverage",
             tuple(r for r in _T1_ROWS if r != "tcn_mv"), "policies", _cols(
        ("vqbet", "diffusion", "mlp", "knn"),
        ("random", 0.07, 0.04, 0.07, 0.01), ("imagenet", 0.41, 0.73, 0.24, 0.09), ("r3m", 0.49, 0.63, 0.27, 0.08),
        ("vc1", 0.38, 0.63, 0.22, 0.07), ("mvp", 0.20, 0.49, 0.11, 0.08), ("byol", 0.23, 0.40, 0.11, 0.04),
        ("byol_t", 0.34, 0.50, 0.16, 0.04), ("moco", 0.57, 0.67, 0.30, 0.07), ("rpt", 0.56, 0.62, 0.30, 0.07),
        ("tcn_sv", 0.07, 0.14, 0.07, 0.01), ("mae", 0.07, 0.06, 0.07, 0.02), ("dynamo", 0.66, 0.73, 0.35, 0.12))),
    4: Table(4, "Fine-tuning an ImageNet ResNet18 with DynaMo", ("imagenet", "dynamo", "dynamo_ft"), "envs", _cols(
        _ENV4, ("imagenet", 3.01, 0.12, 0.41, 0.93), ("dynamo", 3.64, 0.65, 0.66, 0.93),
        ("dynamo_ft", 3.82, 0.67, 0.50, 0.90))),
    5: Table(5, "Ablations, downstream performance relative to full DynaMo (%)",
             ("dynamo", "no_forward", "no_inverse", "no_bottleneck", "no_cov", "no_stopgrad", "short_context"),
             "envs", _cols(
        _ENV4, ("dynamo", 100, 100, 100, 100), ("no_forward", 34, 8, 44, 33), ("no_inverse", 72, 35, 97, 41),
        ("no_bottleneck", 92, 22, 9, 75), ("no_cov", 94, 62, 85, 59), ("no_stopgrad", 1, 5, 9, 0),
        ("short_context", 100, 75, 88, 89)), relative_to="dynamo", default_envs=("toy_robot",)),
    6: Table(6, "Variants with ground-truth actions, relative to full DynaMo (%)", ("dynamo", "inverse_gt", "dynamo_gt"),
             "envs", _cols(_ENV4, ("dynamo", 100, 100, 100, 100), ("inverse_gt", 100, 54, 70, 11),
                           ("dynamo_gt", 97, 29, 94, 86)), relative_to="dynamo"),
}
POLICY_CLASSES = ("vqbet", "diffusion", "mlp", "knn")
POLICY_LABEL = {"vqbet": "VQ-BeT", "diffusion": "Diffusion", "mlp": "MLP (chunking)", "knn": "kNN"}


def get_table(number: int) -> Table:
    if int(number) not in TABLES:
        raise DynamoError(f"--table {number}: known tables are {', '.join(map(str, TABLES))}")
    return TABLES[int(number)]


# ---- budgets --------------------------------------------------------------------------------------------------
# --scale mini: a 2-core CPU (the calibration is in the module doc).
MINI_BUDGETS: dict = {
    "image_size": {"pusht": 64, "toy": 64, "toy_robot": 64, "blockpush": 96, "kitchen": 64, "libero_goal": 64},  # px
    "episodes": {"pusht": 100, "toy": 120, "toy_robot": 120, "blockpush": 100, "kitchen": 100,  # expert demos (seed 0)
                 "libero_goal": 100},                                                          # (10 per goal)
    "pretrain_images": 18_000,     # encoder images seen per method = steps x batch x window x views
    "frames_per_step": 60,         # batch = frames_per_step // (window x views)  (DynaMo 12 x 5 -> 300 steps)
    "ckpt_every": 100,             # pretraining checkpoints (a killed run resumes from the last one)
    "keep_checkpoints": False,     # drop RUN/ckpt once encoder.safetensors is written (~0.3-0.5 GB per run)
    "arch": "resnet18",            # the paper's ResNet18 for every method but MAE
    "mae_arch": "vit_tiny",        # MAE's ViT at CPU scale (ViT-B at paper scale)
    "pretrain_overrides": {},      # any PretrainConfig field for every method (e.g. {"lr": 3e-4})
    "policy": "mlp",               # Tables 1, 4-6 policy class (the paper: VQ-BeT)
    "policy_preset": POLICY_PRESET,  # per env: the row of each policy's PRESETS the overrides apply to
    "policy_overrides": {          # per policy class: PolicyConfig fields (after the env preset)
        "mlp": dict(obs_horizon=2, pred_horizon=8, action_horizon=4, input_noise=0.05, lr=3e-4, steps=2000),
        "vqbet": dict(steps=3000, batch_size=256),
        "diffusion": dict(steps=3000, n_layer=4, n_emb=128, lr=1e-3),
        "knn": dict(),
    },
    "eval_episodes": {"pusht": 10, "toy": 20, "toy_robot": 20, "blockpush": 10, "kitchen": 10, "libero_goal": 20},
    "eval_workers": 2,
    "eval_max_steps": None,        # None: the env's own step limit (Push-T 300, toy 80, blockpush 350)
    "eval_device": "cpu",          # rollout workers' encoder device ("auto": the run's --device)
}

# --scale paper: the paper's settings, for a GPU (appendix B: Tables 7-13; 100 rollouts per evaluation).
PAPER_BUDGETS: dict = {
    "image_size": {"pusht": 224, "toy": 224, "toy_robot": 224, "blockpush": 224, "kitchen": 224, "libero_goal": 224},
    "episodes": {"pusht": 206, "toy": 1000, "toy_robot": 1000, "blockpush": 1000, "kitchen": 566, "libero_goal": 500},
    "pretrain_images": None,       # None: epochs from the preset (DynaMo 40) and each method's DEFAULTS (200 / 400)
    "frames_per_step": None,
    "ckpt_every": 500,
    "keep_checkpoints": True,
    "arch": "resnet18",
    "mae_arch": "vit_b16",
    "pretrain_overrides": {},
    "policy": "vqbet",
    "policy_preset": PAPER_POLICY_PRESET,
    "policy_overrides": {
        "vqbet": {"pusht": dict(epochs=5000), "blockpush": dict(epochs=300), "kitchen": dict(epochs=1000),
                  "libero_goal": dict(epochs=1000),
                  "toy": dict(epochs=300), "toy_robot": dict(epochs=300)},
        "diffusion": {"pusht": dict(epochs=2000), "blockpush": dict(epochs=2000), "toy": dict(epochs=2000),
                      "toy_robot": dict(epochs=2000)},
        "mlp": {"pusht": dict(epochs=2000), "blockpush": dict(epochs=2000), "toy": dict(epochs=2000),
                "toy_robot": dict(epochs=2000)},
        "knn": {},
    },
    "eval_episodes": {"pusht": 100, "toy": 100, "toy_robot": 100, "blockpush": 100, "kitchen": 100, "libero_goal": 100},
    "eval_workers": 8,
    "eval_max_steps": None,
    "eval_device": "auto",
}
SCALES = {"mini": MINI_BUDGETS, "paper": PAPER_BUDGETS}


def budget(scale: str, overrides: dict | None = None) -> dict:
    """The scale's budget dict with ``overrides`` applied; dotted keys reach into nested dicts
    (``{"image_size.pusht": 96, "policy_overrides.mlp.steps": 500}``)."""
    if scale not in SCALES:
        raise DynamoError(f"--scale {scale}: known scales are {', '.join(SCALES)}")
    b = copy.deepcopy(SCALES[scale])
    for key, val in (overrides or {}).items():
        *path, last = key.split(".")
        d = b
        for p in path:
            if not isinstance(d.get(p), dict):
                raise DynamoError(f"budget key {key!r}: {p!r} is not a group of settings")
            d = d[p]
        d[last] = val
    return check_budget(b)


# what each budget entry takes (dynamo.settings): its type and rule; the PER_ENV entries take one value for every
# env, or a {env: value} group (see per_env)
BUDGET_KINDS = {
    "image_size": Any, "episodes": Any, "pretrain_images": int | None, "frames_per_step": int | None,
    "ckpt_every": int, "keep_checkpoints": bool, "arch": str, "mae_arch": str, "pretrain_overrides": dict,
    "policy": str, "policy_preset": Any, "policy_overrides": dict, "eval_episodes": Any, "eval_workers": int,
    "eval_max_steps": int | None, "eval_device": str,
}
BUDGET_RULES = {
    "pretrain_images": ">= 1", "frames_per_step": ">= 1", "ckpt_every": ">= 1", "policy": POLICY_CLASSES,
    "eval_workers": ">= 1", "eval_max_steps": ">= 1",
}
PER_ENV_KINDS = {"image_size": (int, ">= 1"), "episodes": (int, ">= 1"), "eval_episodes": (int, ">= 1"),
                 "policy_preset": (str | None, None)}


def check_budget(b: dict) -> dict:
    """A whole budget through the one settings validator (dynamo.settings): every entry's type and range, the
    per-env groups' envs, ``pretrain_overrides`` as PretrainConfig fields and ``policy_overrides.POLICY[.ENV]`` as
    that policy's config fields. Returns the budget (normalised values) or raises one DynamoError."""
    from dynamo.config import PretrainConfig
    from dynamo.policies import policy_class
    from dynamo.settings import check_dataclass, check_settings, check_value

    where = "budget setting"
    b = check_settings(b, BUDGET_KINDS, BUDGET_RULES, where)
    for key, (kind, rule) in PER_ENV_KINDS.items():
        if isinstance(b.get(key), dict):
            b[key] = check_settings(b[key], dict.fromkeys(ENV_METRIC, kind), dict.fromkeys(ENV_METRIC, rule), where,
                                    prefix=f"{key}.")
        elif key in b:
            b[key] = check_value(key, b[key], kind, rule, where)
    b["pretrain_overrides"] = check_dataclass(PretrainConfig, b.get("pretrain_overrides", {}), where, "pretrain_overrides.")
    pols = check_settings(b.get("policy_overrides", {}), dict.fromkeys(POLICY_CLASSES, dict), None, where,
                          prefix="policy_overrides.")
    for pol, o in pols.items():
        cls, pre = policy_class(pol).config_class, f"policy_overrides.{pol}."
        if o and all(isinstance(v, dict) for v in o.values()):      # per-env entries (paper scale)
            envs = check_settings(o, dict.fromkeys(ENV_METRIC, dict), None, where, prefix=pre)
            pols[pol] = {e: check_dataclass(cls, v, where, f"{pre}{e}.") for e, v in envs.items()}
        elif any(isinstance(v, dict) for v in o.values()):
            raise DynamoError(f"{where} {pre.rstrip('.')} mixes per-env groups and settings; give one or the other")
        else:
            pols[pol] = check_dataclass(cls, o, where, pre)
    b["policy_overrides"] = pols
    return b


def per_env(b: dict, key: str, env: str):
    v = b[key]
    if isinstance(v, dict):
        if env not in v:
            raise DynamoError(f"budget {key!r} has no entry for env {env!r}")
        return v[env]
    return v


# online-encoder images per batch element and camera view; methods not listed: their window (every frame encoded)
ENCODER_IMAGES_PER_SAMPLE = {"byol": 2, "byol_t": 2, "moco": 2, "tcn_sv": 3, "tcn_mv": 3, "mae": 1}


def images_per_sample(method: str, window: int) -> int:
    return ENCODER_IMAGES_PER_SAMPLE.get(method, int(window))


def segment_of(cfg, window: int) -> int | None:
    """L when the row trains on segments of L frames (DynaMo with segment_len > its window), else None."""
    seg = cfg.segment_len
    return int(seg) if cfg.method == "dynamo" and seg and seg > window else None


def pretrain_config(rep: Rep, env: str, seed: int, b: dict, n_views: int, action_dim: int,
                    weights: dict | None = None):
    """(PretrainConfig, window) of an ssl row: env preset, ablation, the method's DEFAULTS, and the scale's budget
    (mini: steps and batch so that steps x batch x images per sample x views = pretrain_images, see the module doc)."""
    from dynamo.config import PRESETS, make_config
    from dynamo.ssl import build_objective

    preset = PRETRAIN_PRESET[env]
    overrides = {"method": rep.method}
    if rep.method == "mae":
        size = per_env(b, "image_size", env)
        overrides.update(arch=b["mae_arch"], arch_kwargs={"img_size": size})
    else:
        overrides["arch"] = b["arch"]
    if rep.weights:                          # fine-tuning (Table 4): the *_ft preset (lr 1e-5, no fd dropout, cosine)
        path = (weights or {}).get(rep.weights)
        if f"{preset}_ft" in PRESETS:
            preset = f"{preset}_ft"
        else:
            overrides.update(lr=1e-5, fd_dropout=0.0, schedule="cosine")
        overrides["init"] = f"{rep.weights}:{path}"
    overrides.update(b.get("pretrain_overrides") or {})
    overrides.update(dict(rep.overrides))
    if rep.weights:                          # ImageNet weights are a torchvision ResNet18
        overrides.update(arch="resnet18", arch_kwargs={})
    overrides.update(seed=int(seed), ckpt_every=int(b["ckpt_every"]))
    cfg = make_config(preset, overrides, ablation=rep.ablation, method_defaults=True)
    window = build_objective(cfg, n_views=n_views, action_dim=action_dim).window
    if b.get("pretrain_images"):
        seg = segment_of(cfg, window)
        if seg:   # segments of L frames, each encoded once: frames_per_step // (L x views) segments a step
            segments = max(1, int(b["frames_per_step"]) // (seg * n_views))
            batch, per_step = segments * (seg - window + 1), segments * seg * n_views
        else:
            per_sample = images_per_sample(rep.method, window) * n_views
            batch = max(1, int(b["frames_per_step"]) // per_sample)
            per_step = batch * per_sample
        steps = max(1, math.ceil(int(b["pretrain_images"]) / per_step))
        cfg = make_config(preset, {**overrides, "batch_size": batch, "steps": steps}, ablation=rep.ablation,
                          method_defaults=True)
    return cfg, window


def budget_split(cfg, window: int, n_views: int) -> dict:
    """How a method's pretraining budget splits: steps x batch x images per sample x views = images (mini; the window
    is the frames each sample holds), or epochs (paper)."""
    ips = images_per_sample(cfg.method, window)
    d = {"batch": int(cfg.batch_size), "window": int(window), "per_sample": ips, "views": int(n_views)}
    seg = segment_of(cfg, window)
    if seg:   # batch counts windows; a step encodes its segments' frames once
        per = seg - window + 1
        segments = max(1, int(round(int(cfg.batch_size) / per)))
        d.update(segment_len=seg, segments=segments, per_sample=seg, batch=segments)
        ips = seg
    if cfg.steps:
        d.update(steps=int(cfg.steps), images=int(cfg.steps) * int(d["batch"]) * ips * int(n_views))
    else:
        d["epochs"] = cfg.epochs
    return d


def policy_overrides(b: dict, policy: str, env: str, seed: int, proprio: bool) -> dict:
    o = dict(b["policy_overrides"].get(policy, {}))
    if o and all(isinstance(v, dict) for v in o.values()):   # per-env entries (paper scale)
        o = dict(o.get(env, {}))
    o["seed"] = int(seed)
    if env in GOAL_CONDITIONED:
        o["goal_conditioned"] = True
    if proprio:
        o["proprio_dims"] = PROPRIO_DIMS[env]
    return o
