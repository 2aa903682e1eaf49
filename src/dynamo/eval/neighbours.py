"""Fig. 2 of the paper: one query frame and its nearest neighbours in each method's embedding, as a PNG grid.

The query is a frame of a held-out episode (the probes' split, :func:`dynamo.data.windows.split_episodes` with
seed 0, 10%); its neighbours are the ``k`` training frames nearest in Euclidean distance of each embedding. Row i
is method i: the query, then its neighbours nearest first (first camera view). Each row is titled with the mean
absolute error of the block position (``block_dims`` of the state) between the neighbours and the query, divided
by that of ``k`` random training frames: near 0 when the embedding sees the block, near 1 when it does not.
"""

from __future__ import annotations

import numpy as np

from dynamo.data.store import EpisodeStore
from dynamo.data.windows import split_episodes
from dynamo.utils import atomic_path, write_bytes


def query_frame(store: EpisodeStore, val_fraction: float = 0.1, seed: int = 0) -> int:
    """Global index of the query: the middle frame of the first held-out episode."""
    _, test = split_episodes(store.n_episodes, val_fraction, seed)
    e = int(test[0]) if len(test) else 0
    return int((store.episode_starts[e] + store.episode_ends[e]) // 2)


def train_frames(store: EpisodeStore, val_fraction: float = 0.1, seed: int = 0) -> np.ndarray:
    """Global indices of the frames of the training episodes (the probes' split): the neighbour candidates."""
    train, _ = split_episodes(store.n_episodes, val_fraction, seed)
    return np.concatenate([np.arange(store.episode_starts[e], store.episode_ends[e]) for e in train])


def nearest_neighbours(emb: np.ndarray, store: EpisodeStore, query: int, k: int = 20, val_fraction: float = 0.1,
                       seed: int = 0) -> np.ndarray:
    """Indices of the ``k`` training frames nearest to frame ``query`` in ``emb`` (N, D), nearest first."""
    cand = train_frames(store, val_fraction, seed)
    d = ((emb[cand].astype(np.float64) - emb[query].astype(np.float64)) ** 2).sum(1)
    return cand[np.argsort(d, kind="stable")[:k]]


def neighbour_figure(store: EpisodeStore, embeddings: dict[str, np.ndarray], out, k: int = 20,
                     block_dims: list[int] | None = None, query: int | None = None, seed: int = 0) -> dict:
    """Write the grid to ``out`` (PNG); returns {"query": i, "neighbours": {method: [indices]}, "block_error_ratio"}."""
    png, info = neighbour_png(store, embeddings, k, block_dims, query, seed)
    with atomic_path(out) as tmp:
        write_bytes(tmp, png)
    return info


def neighbour_png(store: EpisodeStore, embeddings: dict[str, np.ndarray], k: int = 20,
                  block_dims: list[int] | None = None, query: int | None = None, seed: int = 0) -> tuple[bytes, dict]:
    """The grid as PNG bytes (marked as dynamo's picture, :mod:`dynamo.eval.plots`) and what
    :func:`neighbour_figure` returns."""
    from dynamo.eval.plots import figure_png, new_figure

    q = query_frame(store) if query is None else int(query)
    state = store.array("state") if store.has_state else None
    cand = train_frames(store)
    rand = np.random.default_rng(seed).choice(cand, size=min(k, len(cand)), replace=False)
    names = list(embeddings)
    nn = {m: nearest_neighbours(embeddings[m], store, q, k) for m in names}
    ratio = {}
    if state is not None and block_dims:
        base = np.abs(state[rand][:, block_dims] - state[q, block_dims]).mean()
        for m in names:
            ratio[m] = float(np.abs(state[nn[m]][:, block_dims] - state[q, block_dims]).mean() / max(base, 1e-12))

    def img(i):
        return store.frames(int(i), int(i) + 1)[0, 0]     # (H, W, 3), first view

    fig = new_figure(0.9 * (k + 1), 1.15 * len(names) + 0.4, dpi=90)
    axes = fig.subplots(len(names), k + 1, squeeze=False)
    for r, m in enumerate(names):
        for c in range(k + 1):
            ax = axes[r][c]
            ax.axis("off")
            if c == 0:
                ax.imshow(img(q))
                ax.set_title("query", fontsize=6)
            elif c - 1 < len(nn[m]):
                ax.imshow(img(nn[m][c - 1]))
        title = m + (f"  (block error vs random: {ratio[m]:.2f})" if m in ratio else "")
        axes[r][1].text(0.0, 1.12, title, transform=axes[r][1].transAxes, fontsize=7, ha="left", va="bottom")
    fig.subplots_adjust(left=0.01, right=0.99, top=1.0 - 0.35 / (1.15 * len(names) + 0.4), bottom=0.01, wspace=0.05,
                        hspace=0.45)
    info = {"query": q, "neighbours": {m: v.tolist() for m, v in nn.items()}, "block_error_ratio": ratio}
    return figure_png(fig, "neighbours"), info
