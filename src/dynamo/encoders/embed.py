"""Run a frozen encoder over a whole store: (N, V * D) float32 embeddings, views concatenated per frame."""

from __future__ import annotations

import numpy as np
import torch

from dynamo.data.store import EpisodeStore
from dynamo.utils import bf16_supported


@torch.no_grad()
def embed_store(encoder: torch.nn.Module, store: EpisodeStore, batch_size: int = 256, device=None,
                bf16: bool | None = None, progress: bool = False) -> np.ndarray:
    device = torch.device(device or next(encoder.parameters()).device)
    encoder = encoder.to(device).eval()
    use_bf16 = bf16_supported(device.type) if bf16 is None else bf16
    out = []
    rng = range(0, store.n_steps, batch_size)
    if progress:
        from tqdm import tqdm

        rng = tqdm(rng, desc="embedding", unit="batch", leave=False)
    for i in rng:
        fr = store.frames(i, min(i + batch_size, store.n_steps))                 # (b, V, H, W, 3)
        b, V = fr.shape[:2]
        x = torch.from_numpy(fr).to(device).flatten(0, 1).permute(0, 3, 1, 2)   # (b V, 3, H, W)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16):
            s = encoder(x)
        out.append(s.float().reshape(b, V * s.shape[-1]).cpu().numpy())
    return np.concatenate(out).astype(np.float32)
