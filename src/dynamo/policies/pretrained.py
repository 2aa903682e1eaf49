"""A trained policy on disk: ``policy.safetensors`` (weights and normaliser buffers) + ``policy.json`` (nothing pickled).

policy.json holds ``{"policy": name, "config": {...}, **meta}``; ``meta`` is what ``train-policy`` records (encoder
spec and weights hash, image size, views, env, training logs). :func:`load_model` rebuilds the module from the
config (checked by the settings validator) and loads the weights.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from dynamo.errors import DynamoError
from dynamo.policies.base import Policy, config_from_dict
from dynamo.policies.factory import policy_class
from dynamo.settings import one_line
from dynamo.utils import atomic_path, write_json

WEIGHTS = "policy.safetensors"
CONFIG = "policy.json"


def save_policy(policy: Policy, out: str | Path, meta: dict | None = None) -> None:
    """``out``/policy.safetensors + ``out``/policy.json ({"policy", "config", **meta}); each file atomic."""
    from dynamo.utils import save_tensors

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sd = {k: v.detach().cpu().contiguous().clone() for k, v in policy.state_dict().items()}
    with atomic_path(out / WEIGHTS) as tmp:
        save_tensors(tmp, sd)
    write_json(out / CONFIG, {"policy": policy.name, "config": dataclasses.asdict(policy.config), **(meta or {})})


def read_policy_json(path: str | Path) -> dict:
    p = Path(path) / CONFIG
    if not p.is_file():
        raise DynamoError(f"{path}: not a policy folder (no {CONFIG})")
    try:
        return json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DynamoError(f"{p}: corrupt JSON ({str(e).splitlines()[0][:160]})") from None


def load_model(path: str | Path, overrides: dict | None = None) -> tuple[Policy, dict]:
    """(policy module in eval mode, the policy.json dict) from a folder written by ``save_policy``.

    ``overrides`` changes run-time settings (the config class's ``RUNTIME`` fields: VQ-BeT's code sampling
    ``temperature``, the executed ``action_horizon``, ...) of the trained policy; any other field is refused, as
    it would not match the weights. The returned dict's ``config`` is the one in effect; ``overrides`` lists them."""
    from safetensors.torch import load_file

    meta = read_policy_json(path)
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise DynamoError(f"{Path(path) / CONFIG}: not a policy config (no \"config\" object)")
    try:
        cls = policy_class(meta.get("policy", "?"))
    except DynamoError as e:
        raise DynamoError(f"{Path(path) / CONFIG}: {e}") from None
    if overrides:
        runtime = cls.config_class.RUNTIME
        for k in overrides:
            if k not in runtime:
                raise DynamoError(f"--set {k}: not a run-time setting of a trained {cls.name} policy (those are: "
                                  f"{', '.join(runtime)}); the other fields shape its weights, set them at train-policy")
        meta = {**meta, "config": {**meta["config"], **overrides}, "overrides": dict(overrides)}
    where = f"{Path(path) / CONFIG}: policy setting" if not overrides else f"{path} with --set: policy setting"
    policy = cls(config_from_dict(cls.config_class, meta["config"], where))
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
