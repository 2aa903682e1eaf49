"""Data: corrupt or garbage stores and sources are refused with one line naming the array, file or field; nothing
imports as black frames or trains on NaN (issue 13).

Each setup builds its bad input beside the fixtures (``w/bad`` is a copy of the toy store, then broken); the toy
store has 8 episodes of 32 px frames (image chunks of 32 frames), state and action.
"""

from __future__ import annotations

import json
import shutil

import numpy as np

from bad_input import Case


def _zarr(path, mode="r+"):
    import zarr

    return zarr.open_group(str(path), mode=mode)


def _bad(w):
    shutil.copytree(w / "toy", w / "bad")
    return _zarr(w / "bad")


def _set(key, fn):
    """Setup: ``w/bad`` with data/<key> (or meta/<key>) replaced by ``fn(old array)``."""
    def setup(w):
        g = _bad(w)
        x = fn(g[key][:])
        attrs = dict(g[key].attrs)
        del g[key]
        g.array(key, x, chunks=(32, *x.shape[1:]) if x.ndim else None)
        g[key].attrs.update(attrs)
    return setup


def _nan_row(key, row):
    def fn(x):
        x = x.astype(np.float32)
        x[row] = np.nan
        return x
    return _set(f"data/{key}", fn)


def _drop(rel):
    def setup(w):
        _bad(w)
        p = w / "bad" / rel
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return setup


def _dp_zarr(w, **kw):
    import fixtures_formats as F

    return F.make_dp_zarr(w / "dp.zarr", lengths=(6, 5), keys=("img",), **kw)


def _dp(fn):
    def setup(w):
        _dp_zarr(w)
        fn(_zarr(w / "dp.zarr"), w)
    return setup


def _dp_float_nan(w):
    _dp_zarr(w, float_img=True)
    g = _zarr(w / "dp.zarr")
    x = g["data/img"][:]
    x[7, 3, 3, 0] = np.nan
    g["data/img"][:] = x


def _hdf5(fn=None):
    def setup(w):
        import h5py

        import fixtures_formats as F

        F.make_robomimic(w / "demo.hdf5", lengths=(4, 5))
        if fn:
            with h5py.File(w / "demo.hdf5", "r+") as f:
                fn(f)
    return setup


def _hdf5_nan(f):
    x = f["data/demo_1/actions"][:]
    x[2, 0] = np.inf
    f["data/demo_1/actions"][:] = x


def _lerobot(fn):
    def setup(w):
        import fixtures_formats as F

        F.make_lerobot_v21(w / "lr", lengths=(4, 5), image_dtype="image")
        info = json.loads((w / "lr" / "meta" / "info.json").read_text())
        out = fn(info, w / "lr")
        if out is not False:
            (w / "lr" / "meta" / "info.json").write_text(json.dumps(info if out is None else out))
    return setup


def _episodes_jsonl(text):
    def fn(info, root):
        (root / "meta" / "episodes.jsonl").write_text(text)
        return False
    return fn


def _empty_video_folder(w):
    (w / "rec").mkdir()
    (w / "rec" / "episode_0").mkdir()


def _partial_other(w):
    (w / "c.partial").mkdir()
    _zarr(w / "c.partial", mode="w").attrs.update({"env": "toy", "image_size": 64})


_TP = ["--policy", "knn", "--env", "toy", "--out", "{w}/newpol", "--no-progress"]

CASES = [
    # ---- corrupt stores -------------------------------------------------------------------------------------
    Case("train-policy-store-without-episode-ends",
         ["train-policy", "--encoder", "state", "--data", "{w}/bad", *_TP], setup=_drop("meta/episode_ends"),
         says="meta/episode_ends"),
    Case("pretrain-garbage-episode-ends",
         ["pretrain", "--data", "{w}/bad", "--steps", "1", "--out", "{w}/enc", "--no-progress"],
         setup=_set("meta/episode_ends", lambda x: x[::-1].copy()), says="not strictly increasing"),
    Case("probe-float-garbage-episode-ends",
         ["probe", "--encoder", "{w}/run", "--data", "{w}/bad"],
         setup=_set("meta/episode_ends", lambda x: x.astype(np.float64) + 0.5), says="whole step counts"),
    Case("train-policy-episode-ends-past-the-frames",
         ["train-policy", "--encoder", "state", "--data", "{w}/bad", *_TP],
         setup=_set("meta/episode_ends", lambda x: np.r_[x[:-1], x[-1] + 50]), says="data/img"),
    Case("train-policy-missing-image-chunk",
         ["train-policy", "--encoder", "{w}/run", "--data", "{w}/bad", *_TP], setup=_drop("data/img/1.0.0.0"),
         says="chunk 1.0.0.0"),
    Case("pretrain-missing-image-chunk",
         ["pretrain", "--data", "{w}/bad", "--steps", "1", "--out", "{w}/enc", "--no-progress"],
         setup=_drop("data/img/0.0.0.0"), says="data/img: chunk 0.0.0.0"),
    Case("eval-offline-missing-action-chunk",
         ["eval-offline", "--policy", "{w}/pol", "--data", "{w}/bad", "--no-plots", "--no-progress"],
         setup=_drop("data/action/0.0"), says="data/action: chunk 0.0"),
    Case("train-policy-nan-actions",
         ["train-policy", "--encoder", "state", "--data", "{w}/bad", *_TP], setup=_nan_row("action", 7),
         says="data/action: row 7"),
    Case("probe-inf-state",
         ["probe", "--encoder", "{w}/run", "--data", "{w}/bad"], setup=_nan_row("state", 3), says="data/state: row 3"),
    Case("eval-offline-nan-actions-in-the-held-out-episode",
         ["eval-offline", "--policy", "{w}/pol", "--data", "{w}/bad", "--no-plots", "--no-progress"],
         setup=_nan_row("action", -1), says="NaN"),
    Case("pretrain-float-images",
         ["pretrain", "--data", "{w}/bad", "--steps", "1", "--out", "{w}/enc", "--no-progress"],
         setup=_set("data/img", lambda x: x.astype(np.float32)), says="expected uint8"),
    Case("train-policy-action-rows-short",
         ["train-policy", "--encoder", "state", "--data", "{w}/bad", *_TP],
         setup=_set("data/action", lambda x: x[:10]), says="data/action"),
    Case("probe-data-is-a-file",
         ["probe", "--encoder", "{w}/run", "--data", "{w}/toy/.zgroup"], says="not a readable episode store"),
    # ---- import: zarr ---------------------------------------------------------------------------------------
    Case("import-zarr-validate-missing-chunk",
         ["import", "zarr", "{w}/bad"], setup=_drop("data/img/2.0.0.0"), says="chunk 2.0.0.0"),
    Case("import-zarr-copy-missing-chunk-not-black-frames",
         ["import", "zarr", "{w}/dp.zarr", "--out", "{w}/imp", "--no-progress"],
         setup=_dp(lambda g, w: (w / "dp.zarr" / "data" / "img" / "1.0.0.0").unlink()), says="chunk 1.0.0.0"),
    Case("import-zarr-nan-actions",
         ["import", "zarr", "{w}/dp.zarr", "--out", "{w}/imp", "--no-progress"],
         setup=_dp(lambda g, w: g["data/action"].__setitem__((8, 1), np.nan)), says="row 2 holds NaN"),
    Case("import-zarr-nan-float-frames",
         ["import", "zarr", "{w}/dp.zarr", "--out", "{w}/imp", "--no-progress"], setup=_dp_float_nan,
         says="data/img (episode 1, steps 6:11): row 1 holds NaN"),
    Case("import-zarr-episode-ends-2d",
         ["import", "zarr", "{w}/dp.zarr", "--out", "{w}/imp", "--no-progress"],
         setup=_dp(lambda g, w: (g["meta"].__delitem__("episode_ends"),
                                 g["meta"].array("episode_ends", np.array([[6, 11]], np.int64)))),
         says="meta/episode_ends"),
    # ---- import: hdf5, lerobot, video, missing files --------------------------------------------------------
    Case("import-hdf5-demo-without-actions",
         ["import", "hdf5", "{w}/demo.hdf5", "--out", "{w}/imp", "--no-progress"],
         setup=_hdf5(lambda f: f["data/demo_1"].__delitem__("actions")), says="demo_1: no 'actions' array"),
    Case("import-hdf5-inf-actions",
         ["import", "hdf5", "{w}/demo.hdf5", "--out", "{w}/imp", "--no-progress"], setup=_hdf5(_hdf5_nan),
         says="demo_1/actions: row 2 holds NaN or inf"),
    Case("import-hdf5-missing-file",
         ["import", "hdf5", "{w}/nothing.hdf5", "--out", "{w}/imp", "--no-progress"], says="no such file"),
    Case("import-lerobot-info-not-an-object",
         ["import", "lerobot", "{w}/lr", "--out", "{w}/imp", "--no-progress"], setup=_lerobot(lambda i, r: [1, 2]),
         says="not a JSON object"),
    Case("import-lerobot-fps-garbage",
         ["import", "lerobot", "{w}/lr", "--out", "{w}/imp", "--no-progress"],
         setup=_lerobot(lambda i, r: i.update(fps="fast")), says="'fps' must be a positive number"),
    Case("import-lerobot-feature-not-an-object",
         ["import", "lerobot", "{w}/lr", "--out", "{w}/imp", "--no-progress"],
         setup=_lerobot(lambda i, r: i["features"].update({"action": "float32"})), says="features['action']"),
    Case("import-lerobot-data-path-bad-template",
         ["import", "lerobot", "{w}/lr", "--out", "{w}/imp", "--no-progress"],
         setup=_lerobot(lambda i, r: i.update(data_path="data/{shard}.parquet")), says="data_path"),
    Case("import-lerobot-episodes-jsonl-without-index",
         ["import", "lerobot", "{w}/lr", "--out", "{w}/imp", "--no-progress"],
         setup=_lerobot(_episodes_jsonl('{"tasks": ["push"], "length": 4}\n')), says="'episode_index' is None"),
    Case("import-lerobot-missing-parquet",
         ["import", "lerobot", "{w}/lr", "--out", "{w}/imp", "--no-progress"],
         setup=_lerobot(lambda i, r: (r / "data" / "chunk-000" / "episode_000001.parquet").unlink() or False),
         says="missing data file"),
    Case("import-video-empty-episode-folder",
         ["import", "video", "{w}/rec", "--out", "{w}/imp", "--no-progress"], setup=_empty_video_folder,
         says="no episode folders"),
    # ---- collect --------------------------------------------------------------------------------------------
    Case("collect-into-a-corrupt-store",
         ["collect", "toy", "--episodes", "2", "--image-size", "8", "--out", "{w}/bad", "--no-progress"],
         setup=_drop("meta/episode_ends"), says="not a dataset from `dynamo collect`"),
    Case("collect-beside-a-partial-of-other-settings",
         ["collect", "toy", "--episodes", "2", "--image-size", "8", "--out", "{w}/c", "--no-progress"],
         setup=_partial_other, says="other settings"),
    Case("collect-onto-a-users-folder-named-like-its-partial",
         ["collect", "toy", "--episodes", "2", "--image-size", "32", "--out", "{w}/new", "--no-progress"],
         setup=lambda w: ((w / "new.partial").mkdir(), (w / "new.partial" / "notes.txt").write_text("mine")),
         says="not made by dynamo"),
]
