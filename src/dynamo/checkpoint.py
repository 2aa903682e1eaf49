"""The run folder of a pretraining run: its checkpoints (safetensors for tensors, JSON for everything else;
nothing pickled is ever loaded) and what ``--resume`` / ``--overwrite`` may touch (:func:`claim_run`).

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
from contextlib import nullcontext
from pathlib import Path

import torch

from dynamo.errors import DynamoError
from dynamo.settings import one_line
from dynamo.utils import save_tensors, write_json, write_text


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
    ckdir = run / "ckpt"
    final = ckdir / f"step-{step:07d}"
    tmp = ckdir / f".step-{step:07d}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        save_tensors(tmp / "model.safetensors", {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()})
        otensors, ometa = _flatten_optim(opt)
        save_tensors(tmp / "optim.safetensors", otensors)
        rng = {"torch": torch.get_rng_state()}
        if torch.cuda.is_available():
            rng["cuda"] = torch.cuda.get_rng_state()
        save_tensors(tmp / "rng.safetensors", rng)
        write_text(tmp / "state.json", json.dumps({"step": step, "optim": ometa, **extra}, default=float))
    except BaseException as e:         # a full disk, a kill: no half checkpoint is left behind
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError) and e.errno is not None and e.filename is not None:
            raise OSError(e.errno, e.strerror, str(final / Path(e.filename).name)) from None   # the name it keeps
        raise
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


class _Corrupt(Exception):
    """What is wrong with one file of a checkpoint (becomes the "corrupt checkpoint" DynamoError)."""


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def check_state(state, latest: dict, total: int | None = None) -> dict:
    """``state.json`` of a checkpoint, checked: a JSON object with an integer ``step`` in [0, total], the step that
    ckpt/LATEST names, and the optimiser's ``optim`` object; else :class:`_Corrupt` saying which field."""
    if not isinstance(state, dict):
        raise _Corrupt(f"state.json is {type(state).__name__}, not a JSON object")
    step = state.get("step")
    if not _is_int(step):
        raise _Corrupt("state.json has no integer step" if step is None else f"state.json: step {step!r} is not an integer")
    if step < 0:
        raise _Corrupt(f"state.json: step {step} is negative")
    if step != latest["step"]:
        raise _Corrupt(f"state.json: step {step} is not the step {latest['step']} that ckpt/LATEST names")
    if total is not None and step > total:
        raise _Corrupt(f"state.json: step {step} is past the run's {total} steps")
    if not isinstance(state.get("optim"), dict) or not isinstance(state["optim"].get("state"), dict):
        raise _Corrupt("state.json has no optimiser state (optim)")
    return state


def check_rng(rng: dict) -> dict:
    """``rng.safetensors``: a torch generator state (uint8 vector), and a CUDA one where saved."""
    for k in ("torch", "cuda"):
        t = rng.get(k)
        if t is None and k == "cuda":
            continue
        if t is None:
            raise _Corrupt("rng.safetensors has no torch generator state")
        if t.dtype != torch.uint8 or t.ndim != 1 or t.numel() == 0:
            raise _Corrupt(f"rng.safetensors: {k} is {tuple(t.shape)} {t.dtype}, not a generator state (uint8 vector)")
    return rng


def load_checkpoint(run: Path, model: torch.nn.Module, opt, total: int | None = None) -> dict:
    """Restore model, optimiser and RNG states from ``run``'s latest checkpoint; returns its state.json. Every file
    is checked first (``total``: the run's steps, which the checkpoint's step may not pass); anything wrong is a
    one-line "corrupt checkpoint" DynamoError naming the checkpoint and the field."""
    from safetensors.torch import load_file

    latest = read_latest(run)
    if latest is None:
        raise DynamoError(f"{run}: nothing to resume (no ckpt/LATEST)")
    d = run / "ckpt" / latest["dir"]
    cpu_rng = torch.get_rng_state()
    try:
        try:
            state = json.loads((d / "state.json").read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise _Corrupt(f"state.json is not JSON ({one_line(e)})") from None
        check_state(state, latest, total)
        rng = check_rng(load_file(str(d / "rng.safetensors")))
        model.load_state_dict(load_file(str(d / "model.safetensors")))
        opt.load_state_dict(_unflatten_optim(load_file(str(d / "optim.safetensors")), state["optim"]))
        _match_param_layout(opt)
        torch.set_rng_state(rng["torch"])
        if "cuda" in rng and torch.cuda.is_available():
            torch.cuda.set_rng_state(rng["cuda"])
    except DynamoError:
        raise
    except Exception as e:
        torch.set_rng_state(cpu_rng)
        raise DynamoError(f"{d}: corrupt checkpoint ({one_line(e)})") from None
    return state


# what a run folder holds (dynamo.train): all of it, and only it, is replaced by --overwrite
RUN_OUTPUTS = ("config.json", "ckpt", "encoder.safetensors", "encoder.json", "tb", "log.jsonl")


def claim_run(out: Path, data, init=None, resume: bool = False, overwrite: bool = False):
    """The output rule (dynamo.outputs) for a run folder, checked before training starts; returns a context for
    the training (a folder it made and left empty goes on failure).

    A new or empty folder is made and marked. One an earlier pretrain made needs --resume, which never starts
    over (the folder must hold a checkpoint, ckpt/LATEST), or --overwrite (its RUN_OUTPUTS are removed first, every
    other file stays). A run with a checkpoint but no mark (written by ``dynamo.train.pretrain`` itself, or before
    marks) may be resumed. --out equal to, inside or containing --data (or the --init weights) is refused.
    """
    from dynamo.outputs import check_inputs, check_output, claimed, input_paths, read_marker, remove_own

    inputs = input_paths(data, init)
    if resume and overwrite:
        raise DynamoError("give --resume (continue the run in --out) or --overwrite (start it afresh), not both")
    if resume:
        check_inputs(out, inputs)
        m = read_marker(out)
        if m is not None and m["verb"] != "pretrain":
            raise DynamoError(f"--out {out} was written by dynamo {m['verb']}, not dynamo pretrain; nothing to resume")
        if not (out / "ckpt" / "LATEST").is_file():
            hint = ("start it afresh with --overwrite instead" if m is not None else
                    "run without --resume to start it" if not out.exists() else "choose another --out")
            raise DynamoError(f"--resume: {out} holds no checkpoint (ckpt/LATEST) to continue; {hint}")
        return nullcontext()
    if check_output(out, verb="pretrain", inputs=inputs, overwrite=overwrite) == "own":
        remove_own(out, RUN_OUTPUTS)
    return claimed(out, verb="pretrain", overwrite=True)
