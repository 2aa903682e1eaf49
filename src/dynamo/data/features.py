"""Embedding cache: encode a store once with a frozen encoder, keep the result beside the dataset.

Layout: for a store at ``DATA`` the cache lives in the sibling folder ``DATA.embeddings/``::

    DATA.embeddings/<key>.npy     (N, V*E) float32   embeddings of every step, views concatenated per frame
    DATA.embeddings/<key>.json    what the key stands for (encoder spec, weights hash, image size, views, steps)

``key`` hashes the encoder's ``weights_hash``, the image size, the store's views, its episode boundaries and
``EpisodeStore.fingerprint()`` (a hash streamed over the stored bytes of every image chunk), so a changed encoder
(new checkpoint, new weights) or a changed dataset, even one replaced by another of the same shape, gets a fresh
file; each file is written atomically. Where the dataset's folder is not writable (a read-only dataset) the cache
goes to ``$XDG_CACHE_HOME/dynamo/embeddings/`` (default ``~/.cache``), and if that fails too the embeddings are
used uncached; either way one line says so. Encoding is batched, without gradients, under bf16 autocast where
``dynamo.utils.bf16_supported`` says the device is fast at it (results are stored as float32).

``--encoder state`` is not an encoder: :func:`store_features` then returns the dataset's ground-truth state.

A policy's input at one step is :func:`feature_row`: the embedding (or that state) followed by the first
``proprio_dims`` state dims. The cache here, the deployed policy and the exported TorchScript / ONNX module all
build it with that one function.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from dynamo.errors import DynamoError

CACHE_FORMAT = 2   # 2: the key covers the frames' bytes
STATE = "state"


def autocast(device: str):
    from dynamo.utils import bf16_supported

    dev = str(device).split(":")[0]
    if bf16_supported(str(device)):
        return torch.autocast(dev, dtype=torch.bfloat16)
    return contextlib.nullcontext()


@torch.no_grad()
def embed_frames(encoder, frames: np.ndarray | torch.Tensor, device: str = "cpu") -> np.ndarray:
    """frames (B, V, H, W, 3) uint8 -> (B, V*E) float32, every view through the same frozen encoder."""
    x = torch.as_tensor(np.asarray(frames))
    B, V = x.shape[:2]
    x = x.to(device).permute(0, 1, 4, 2, 3).flatten(0, 1)          # (B*V, 3, H, W)
    x = x.contiguous(memory_format=torch.channels_last)             # NHWC: the fast layout for CPU convolutions
    with autocast(device):
        z = encoder(x)
    return z.float().reshape(B, V * z.shape[-1]).cpu().numpy()


def feature_row(embedding: torch.Tensor | None, state: torch.Tensor | None, proprio_dims: int) -> torch.Tensor:
    """The policy features of each step (..., D) float32: ``embedding`` (..., V*E), or the ``state`` itself when
    ``embedding`` is None (``--encoder state``), then the first ``proprio_dims`` dims of ``state`` (proprioception).

    Plain torch ops on tensors, so the exported module traces the very function the cache and deployment run."""
    parts = [state.float() if embedding is None else embedding.float()]
    if proprio_dims:
        parts.append(state.float()[..., :proprio_dims])
    return torch.cat(parts, -1) if len(parts) > 1 else parts[0]


def cache_key(store, encoder) -> str:
    ident = {
        "format": CACHE_FORMAT,
        "weights_hash": str(getattr(encoder, "weights_hash", "")),
        "image": list(store.image_shape),
        "views": list(store.views),
        "episode_ends": hashlib.sha256(np.asarray(store.episode_ends, np.int64).tobytes()).hexdigest()[:16],
    }
    if not ident["weights_hash"]:
        raise DynamoError("embedding cache: the encoder has no weights_hash (load it with dynamo.encoders.load_encoder)")
    ident["frames"] = store.fingerprint()
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


def cache_dir(store) -> Path:
    return Path(store.path).parent / (Path(store.path).name + ".embeddings")


def fallback_cache_dir(store) -> Path:
    """Where the cache of a store in a read-only folder goes: the user's cache, one folder per store path."""
    import os

    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    where = hashlib.sha256(str(Path(store.path).resolve()).encode()).hexdigest()[:12]
    return base / "dynamo" / "embeddings" / f"{Path(store.path).name}-{where}"


def cache_path(store, encoder) -> Path:
    return cache_dir(store) / f"{cache_key(store, encoder)}.npy"


def _say(msg: str) -> None:
    import sys

    print(f"dynamo: note: {msg}", file=sys.stderr, flush=True)


def _save(z: np.ndarray, name: str, dirs: list[Path], info: dict) -> Path | None:
    """Write the cache file ``name`` into the first of ``dirs`` that takes it; one line when that is not the
    first, or when none is (then nothing is cached). Returns the file written, or None."""
    from dynamo.utils import atomic_path, write_json

    errors = []
    for d in dirs:
        path = d / name
        try:
            with atomic_path(path) as tmp:
                with open(tmp, "wb") as f:
                    np.save(f, z)
            write_json(path.with_suffix(".json"), info)
        except OSError as e:
            errors.append(f"{d}: {e.strerror or type(e).__name__}")
            continue
        if errors:
            _say(f"the embedding cache cannot be written beside the dataset ({errors[0]}); it is in {d} instead")
        return path
    _say(f"the embedding cache cannot be written ({'; '.join(errors)}); the embeddings are not cached")
    return None


def embed_store(store, encoder, batch_size: int = 64, device: str = "cpu", use_cache: bool = True,
                progress: bool = False) -> np.ndarray:
    """(N, V*E) embeddings of every step of ``store``, from the cache when the key matches."""
    from dynamo.data.store import first_bad_row
    from dynamo.utils import progress_bar

    name = f"{cache_key(store, encoder)}.npy" if use_cache else None
    dirs = [cache_dir(store), fallback_cache_dir(store)]
    for path in [d / name for d in dirs] if use_cache else []:
        if path.is_file():
            try:
                z = np.load(path)
                if z.shape[0] == store.n_steps:
                    return z
            except (ValueError, OSError):
                pass  # a corrupt cache file: recompute it
    encoder = encoder.to(device).eval()
    out = []
    with progress_bar(-(-store.n_steps // batch_size), "encode", enabled=progress, leave=False) as bar:
        for s in range(0, store.n_steps, batch_size):
            out.append(embed_frames(encoder, store.frames(s, min(s + batch_size, store.n_steps)), device))
            bar.update()
    z = np.concatenate(out, 0).astype(np.float32)
    bad = first_bad_row(z)
    if bad is not None:
        raise DynamoError(f"encoder {getattr(encoder, 'spec', '') or ''}: the embedding of step {bad} of {store.path} "
                          "is NaN or inf (broken encoder weights?)")
    if use_cache:
        _save(z, name, dirs, {
            "encoder": str(getattr(encoder, "spec", "")), "weights_hash": str(getattr(encoder, "weights_hash", "")),
            "image": list(store.image_shape), "views": list(store.views), "steps": store.n_steps,
            "shape": list(z.shape),
        })
    return z


def store_features(store, encoder_spec: str, proprio_dims: int = 0, device: str = "cpu", batch_size: int = 64,
                   progress: bool = False) -> tuple[np.ndarray, dict]:
    """Per-step policy inputs for a store: (N, D) features and a dict describing them (for policy.json).

    ``encoder_spec == "state"`` gives the ground-truth state; otherwise the cached embeddings of the encoder loaded
    from the spec. ``proprio_dims`` > 0 appends the first k state dims (proprioception) to the features.
    """
    emb = None
    if encoder_spec == STATE:
        if not store.has_state:
            raise DynamoError(f"{store.path}: --encoder state needs data/state in the dataset")
        info = {"encoder": STATE, "embed_dim": int(store.data["state"].shape[1]), "weights_hash": STATE}
    else:
        from dynamo.encoders import load_encoder

        enc = load_encoder(encoder_spec, device=device)
        emb = torch.from_numpy(embed_store(store, enc, batch_size=batch_size, device=device, progress=progress))
        spec = encoder_spec
        if Path(spec).is_dir():
            spec = str(Path(spec).resolve())
        info = {"encoder": spec, "embed_dim": int(enc.embed_dim) if hasattr(enc, "embed_dim") else None,
                "weights_hash": enc.weights_hash}
    if proprio_dims and not store.has_state:
        raise DynamoError(f"{store.path}: proprioception needs data/state in the dataset")
    if proprio_dims and int(proprio_dims) > store.array("state").shape[1]:
        raise DynamoError(f"--proprio {proprio_dims} (proprio_dims): the state of {store.path} has only "
                          f"{store.array('state').shape[1]} dims")
    state = torch.from_numpy(store.array("state")) if emb is None or proprio_dims else None
    feats = feature_row(emb, state, proprio_dims).numpy().astype(np.float32)      # a copy: never the store's array
    info.update({"image_size": list(store.image_shape), "n_views": store.n_views, "proprio_dims": int(proprio_dims)})
    return feats, info
