"""The policy registry: a name (``--policy``) -> its Policy class, its config with a preset and overrides applied.

Each entry names a module and a class, imported on first use, so `import dynamo.policies` does not pull in
diffusers or vector_quantize_pytorch. A policy's presets (Tables 11-13 and the CPU rows) are the ``PRESETS`` dict
of the module that defines its config class (``<policy>/configuration.py``).
"""

from __future__ import annotations

import importlib

from dynamo.errors import DynamoError
from dynamo.policies.base import Policy, PolicyConfig, config_from_dict

# policy name -> (module, class)
POLICIES = {
    "vqbet": ("dynamo.policies.vqbet.modeling", "VQBeTPolicy"),
    "diffusion": ("dynamo.policies.diffusion.modeling", "DiffusionPolicy"),
    "mlp": ("dynamo.policies.mlp.modeling", "MLPPolicy"),
    "knn": ("dynamo.policies.knn.modeling", "KNNPolicy"),
    "baku": ("dynamo.policies.baku.modeling", "BakuPolicy"),
}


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
    presets = policy_presets(name)
    d = {}
    if env is not None:
        if strict and env not in presets:
            raise DynamoError(f"{name}: no preset {env!r}; known: {', '.join(presets) or '(none)'}")
        d.update(presets.get(env, {}))
    d.update({k: v for k, v in overrides.items() if v is not None})
    return config_from_dict(cls, d, f"{name} setting")


NO_PRESET = "none"   # --preset none: the policy's generic defaults, whatever the env


def policy_presets(name: str) -> dict:
    """The policy's hyperparameter rows by name (the ``PRESETS`` of its configuration module)."""
    cls = policy_class(name).config_class
    return getattr(importlib.import_module(cls.__module__), "PRESETS", {})


def preset_row(env: str | None, preset: str | None) -> tuple[str | None, bool]:
    """(the row to apply, whether it was asked for by name): ``preset`` when given (``none``: no row), else the
    env's own row, if the policy has one."""
    if preset == NO_PRESET:
        return None, True
    return (preset, True) if preset is not None else (env, False)


def preset_line(name: str, env: str | None, source: str | None, preset: str | None) -> str:
    """One line: the env (and where it came from) and the preset row the ``name`` policy is trained with."""
    from dynamo.data.store import env_line

    row, named = preset_row(env, preset)
    presets = policy_presets(name)
    if named and row is not None and row not in presets:
        raise DynamoError(f"{name}: no preset {row!r}; known: {', '.join(presets) or '(none)'}, none")
    if row is None:
        what = "none (--preset none: the policy's defaults)" if named else "none"
    elif row in presets:
        what = f"{row}" + (" (from --preset)" if named else "")
    else:
        what = f"none ({name} has no {row!r} row: its defaults)"
    if env is None and not named:
        return f"{env_line(env, source)}: the generic defaults, no preset"
    return f"{env_line(env, source)}, preset: {what}"
