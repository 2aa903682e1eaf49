"""Embedding cache: encoded once beside the dataset, keyed by the encoder's weights, views concatenated."""

import numpy as np
import torch

from dynamo.encoders import SmallCNNEncoder, load_encoder, save_encoder
from dynamo.data.features import cache_dir, cache_path, embed_store, embed_frames, store_features


def make_run(path, seed):
    torch.manual_seed(seed)
    save_encoder(SmallCNNEncoder(embed_dim=8, width=8), path, {"arch": "small_cnn", "arch_kwargs": {"embed_dim": 8, "width": 8}})
    return path


def test_cache_written_reused_and_recomputed_when_encoder_changes(tmp_path, toy_store, monkeypatch):
    import dynamo.data.features as cache

    run = make_run(tmp_path / "run", 0)
    enc = load_encoder(str(run))
    z = embed_store(toy_store, enc, batch_size=16)
    assert z.shape == (toy_store.n_steps, 8) and z.dtype == np.float32
    path = cache_path(toy_store, enc)
    assert path.is_file() and path.parent == cache_dir(toy_store) == toy_store.path.parent / "toy32.embeddings"
    assert path.with_suffix(".json").is_file()
    # matches a direct encoding of the frames
    direct = embed_frames(enc, toy_store.frames(0, 5))
    assert np.allclose(z[:5], direct, atol=1e-5)

    # second call: read from the cache, nothing encoded
    calls = []
    real = cache.embed_frames
    monkeypatch.setattr(cache, "embed_frames", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert np.array_equal(embed_store(toy_store, load_encoder(str(run))), z)
    assert calls == []

    # the run's weights change (a new checkpoint in the same folder): another key, recomputed
    make_run(run, 1)
    enc2 = load_encoder(str(run))
    assert enc2.weights_hash != enc.weights_hash and cache_path(toy_store, enc2) != path
    z2 = embed_store(toy_store, enc2)
    assert calls and not np.allclose(z2, z)
    assert path.is_file() and cache_path(toy_store, enc2).is_file()   # both kept: switching back costs nothing


def test_views_concatenated_per_frame(tmp_path, toy_store_2v):
    enc = load_encoder(str(make_run(tmp_path / "run", 0)))
    z = embed_store(toy_store_2v, enc, use_cache=False)
    assert z.shape == (toy_store_2v.n_steps, 16)
    fr = toy_store_2v.frames(0, 3)                                  # (3, 2, H, W, 3)
    v0 = embed_frames(enc, fr[:, :1])
    v1 = embed_frames(enc, fr[:, 1:])
    assert np.allclose(z[:3], np.concatenate([v0, v1], 1), atol=1e-5)
    assert not list(cache_dir(toy_store_2v).glob("*.npy"))          # use_cache=False writes nothing


def test_state_encoder_and_proprio(toy_store):
    feats, info = store_features(toy_store, "state")
    assert np.array_equal(feats, toy_store.array("state")) and info["encoder"] == "state"
    feats_p, info_p = store_features(toy_store, "state", proprio_dims=2)
    assert feats_p.shape[1] == feats.shape[1] + 2 and np.array_equal(feats_p[:, -2:], feats[:, :2])
    assert info_p["image_size"] == [32, 32] and info_p["n_views"] == 1


def _store(path, seed, overwrite=False):
    from dynamo.data.writer import write_store

    rng = np.random.default_rng(seed)
    eps = [{"frames": rng.integers(0, 255, (6, 1, 16, 16, 3), dtype=np.uint8), "action": np.zeros((6, 2), np.float32)}
           for _ in range(3)]
    return write_store(path, eps, overwrite=overwrite)


def test_a_replaced_dataset_of_the_same_shape_is_encoded_again(tmp_path):
    """Issue 13: the key covers the frames' bytes, so a store replaced by another of the same shape (same episode
    boundaries, same views) does not reuse the old embeddings."""
    enc = load_encoder(str(make_run(tmp_path / "run", 0)))
    a = _store(tmp_path / "d", seed=0)
    za = embed_store(a, enc)
    key_a = cache_path(a, enc)
    b = _store(tmp_path / "d", seed=1, overwrite=True)           # same shape, other frames
    assert list(b.episode_ends) == list(a.episode_ends)
    assert cache_path(b, enc) != key_a
    zb = embed_store(b, enc)
    assert not np.allclose(za, zb)
    assert np.allclose(zb[:4], embed_frames(enc, b.frames(0, 4)), atol=1e-5)
    # one changed frame is enough
    import zarr

    zarr.open_group(str(b.path), mode="r+")["data/img"][17] = 0
    assert cache_path(b, enc) != cache_path(_store(tmp_path / "e", seed=1), enc)


def test_an_unwritable_cache_folder_falls_back_with_one_line(tmp_path, monkeypatch, capsys):
    """A dataset whose folder cannot take the cache (read-only; here a file stands where the cache folder goes, which
    fails for root too) is cached in the user's cache instead, with one line saying so; if that fails too, the
    embeddings are computed uncached, again with one line, and never a traceback."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    enc = load_encoder(str(make_run(tmp_path / "run", 0)))
    s = _store(tmp_path / "d", seed=0)
    cache_dir(s).write_text("in the way")
    capsys.readouterr()
    z = embed_store(s, enc)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be written beside the dataset" in err[0] and str(tmp_path / "xdg") in err[0]
    assert list((tmp_path / "xdg").rglob("*.npy"))
    calls = []
    import dynamo.data.features as cache

    monkeypatch.setattr(cache, "embed_frames", lambda *a, **k: calls.append(1))
    assert np.array_equal(embed_store(s, enc), z) and not calls   # read back from the fallback
    monkeypatch.undo()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "d.embeddings" / "x"))  # under the file: fails too
    capsys.readouterr()
    assert np.allclose(embed_store(s, enc), z, atol=1e-6)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not cached" in err[0]


def test_fingerprint_streams_chunks_and_names_a_missing_one(tmp_path):
    import pytest

    from dynamo import DynamoError
    from dynamo.data.store import EpisodeStore

    s = _store(tmp_path / "d", seed=0)
    assert s.fingerprint() == EpisodeStore(s.path).fingerprint() == _store(tmp_path / "d2", seed=0).fingerprint()
    assert s.fingerprint() != _store(tmp_path / "d3", seed=1).fingerprint()
    (s.path / "data" / "img" / "0.0.0.0").unlink()
    with pytest.raises(DynamoError, match=r"data/img: chunk 0\.0\.0\.0 \(rows 0-17\) is missing"):
        EpisodeStore(s.path)
