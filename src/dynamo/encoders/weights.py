"""Reading weight files: safetensors, or torch files loaded with weights_only=True (nothing pickled runs)."""

from __future__ import annotations

from pathlib import Path

import torch

from dynamo.errors import DynamoError


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """A state dict from .safetensors, or from a torch file loaded with weights_only=True (nothing pickled runs)."""
    path = Path(path)
    if not path.is_file():
        raise DynamoError(f"{path}: weights file not found")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            return load_file(str(path))
        sd = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as e:
        raise DynamoError(f"{path}: cannot read weights ({type(e).__name__}: {str(e).splitlines()[0][:200]})") from None
    for key in ("state_dict", "model", "r3m"):  # common wrappers of published checkpoints
        if isinstance(sd, dict) and key in sd and isinstance(sd[key], dict):
            sd = sd[key]
    if not isinstance(sd, dict):
        raise DynamoError(f"{path}: expected a state dict, found {type(sd).__name__}")
    return sd
