"""Checkpoints of a pretraining run: safetensors for tensors, JSON for everything else (nothing pickled is ever
loaded).

    RUN/ckpt/step-000500/   model.safetensors, optim.safetensors, rng.safetensors, state.json
    RUN/ckpt/LATEST         {"step": 500, "dir": "step-000500"}: the newest whole checkpoint

A checkpoint is written to a ``.tmp`` folder and renamed, then LATEST is replaced atomically, so a kill at any
moment leaves the previous checkpoint whole. Restoring one restores model, optimiser and RNG states: with the
batches a function of the step, a resumed run equals an uninterrupted one.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import torch

from dynamo.errors import DynamoError
from dynamo.settings import one_line
from dynamo.utils import write_json


def _flatten_optim(opt: torch.optim.Optimizer) -> tuple[dict, dict]:
    sd = opt.state_dict()
    tensors, meta = {}, {"param_groups": sd["param_groups"], "state": {}}
    for pid, st in sd["state"].items():
        meta["state"][str(pid)] = {}
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{pid}.{k}"] = v.detach().cpu().contiguous()
                meta["state"][str(pid)][k] = "__tensor__"
            else:
                meta["state"][str(pid)][k] = v
    return tensors, meta


def _unflatten_optim(tensors: dict, meta: dict) -> dict:
    state = {}
    for pid, st in meta["state"].items():
        state[int(pid)] = {k: (tensors[f"{pid}.{k}"] if v == "__tensor__" else v) for k, v in st.items()}
    return {"state": state, "param_groups": meta["param_groups"]}


def save_checkpoint(run: Path, step: int, model: torch.nn.Module, opt, extra: dict, keep: int = 2) -> Path:
    from safetensors.torch import save_file

    ckdir = run / "ckpt"
    final = ckdir / f"step-{step:07d}"
    tmp = ckdir / f".step-{step:07d}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp / "model.safetensors"))
    otensors, ometa = _flatten_optim(opt)
    save_file(otensors, str(tmp / "optim.safetensors"))
    rng = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        rng["cuda"] = torch.cuda.get_rng_state()
    save_file(rng, str(tmp / "rng.safetensors"))
    (tmp / "state.json").write_text(json.dumps({"step": step, "optim": ometa, **extra}, default=float))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    write_json(ckdir / "LATEST", {"step": step, "dir": final.name})
    for old in sorted(p for p in ckdir.glob("step-*") if p != final)[:-max(keep - 1, 0) or None]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def _match_param_layout(opt: torch.optim.Optimizer) -> None:
    """Give each loaded optimiser state tensor shaped like its parameter the parameter's memory format: they are
    saved contiguous, and the fused AdamW step pairs elements by memory position, so a channels_last weight with
    contiguous moments would be updated with another element's moments."""
    for group in opt.param_groups:
        for p in group["params"]:
            st = opt.state.get(p, {})
            for k, v in st.items():
                if torch.is_tensor(v) and v.shape == p.shape and v.stride() != p.stride():
                    st[k] = torch.empty_like(p, dtype=v.dtype).copy_(v)


def read_latest(run: Path) -> dict | None:
    """``RUN/ckpt/LATEST`` as {"step": int, "dir": "step-..."}, None when there is none; anything else in it is a
    DynamoError naming the file (nothing is written or trained first)."""
    latest = Path(run) / "ckpt" / "LATEST"
    if not latest.is_file():
        return None
    try:
        d = json.loads(latest.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DynamoError(f"{latest}: corrupt checkpoint pointer, not JSON ({one_line(e)})") from None
    ok = (isinstance(d, dict) and isinstance(d.get("step"), int) and not isinstance(d["step"], bool)
          and d["step"] >= 0 and isinstance(d.get("dir"), str) and d["dir"].startswith("step-") and "/" not in d["dir"])
    if not ok:
        raise DynamoError(f"{latest}: corrupt checkpoint pointer: expected {{\"step\": N, \"dir\": \"step-...\"}}, "
                          f"got {latest.read_text()[:80]!r}")
    return d


def load_checkpoint(run: Path, model: torch.nn.Module, opt) -> dict:
    from safetensors.torch import load_file

    latest = read_latest(run)
    if latest is None:
        raise DynamoError(f"{run}: nothing to resume (no ckpt/LATEST)")
    d = run / "ckpt" / latest["dir"]
    try:
        model.load_state_dict(load_file(str(d / "model.safetensors")))
        state = json.loads((d / "state.json").read_text())
        opt.load_state_dict(_unflatten_optim(load_file(str(d / "optim.safetensors")), state["optim"]))
        _match_param_layout(opt)
        rng = load_file(str(d / "rng.safetensors"))
    except DynamoError:
        raise
    except Exception as e:
        raise DynamoError(f"{d}: corrupt checkpoint ({one_line(e)})") from None
    torch.set_rng_state(rng["torch"])
    if "cuda" in rng and torch.cuda.is_available():
        torch.cuda.set_rng_state(rng["cuda"])
    return state
