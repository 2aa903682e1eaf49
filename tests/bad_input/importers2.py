"""Round two (issue 23, item 7): malformed inputs to the importers, and stores that zarr cannot decode.

Each is one line naming the file or member and the problem, exit 2, and nothing written: a video folder with junk or
a pickled (object) .npy, a frame of another size, actions of 0 columns; an HDF5 file whose demo is a dataset or
whose links lead nowhere (an external link to a missing file, a soft-link cycle, a dangling soft link); a zarr store
compressed with a codec that is not installed here, or whose .zattrs is not JSON (import and pretrain --data alike).
Inputs are tiny (16 px frames, a few steps) and made without a video encoder.
"""

from __future__ import annotations

import json
import shutil

import numpy as np

from bad_input import Case

IMP = ["--out", "{w}/imp", "--no-progress"]
PT = ["pretrain", "--steps", "1", "--preset", "toy", "--arch", "small_cnn", "--batch-size", "4", "--out", "{w}/enc",
      "--no-progress"]


def _nothing_written(*names):
    def after(w):
        made = [n for n in ("imp", "enc", *names) if (w / n).exists()]
        left = [p.name for p in w.iterdir() if p.name.startswith(".") or p.name.endswith(".partial")]
        assert not made and not left, f"written: {made + left}"
    return after


def _imported(w):
    from dynamo.data.store import EpisodeStore

    assert EpisodeStore(w / "imp").n_episodes == 2


# ---- video: SRC/ep_<e>/{cam.npy (T, 16, 16, 3) uint8, actions.npy (T, 2)} -----------------------------------------
def _rec(w, lengths=(4, 5)):
    for e, T in enumerate(lengths):
        d = w / "rec" / f"ep_{e}"
        d.mkdir(parents=True)
        np.save(d / "cam.npy", np.full((T, 16, 16, 3), 40 * e, np.uint8))
        np.save(d / "actions.npy", np.ones((T, 2), np.float32))
    return w / "rec"


def _rec_with(name, write, episode=0):
    def setup(w):
        write(_rec(w) / f"ep_{episode}" / name)
    return setup


def _object_npy(p):
    np.save(p, np.array([{"operator": "me"}, None], dtype=object), allow_pickle=True)


def _png_folder(w, odd=True):
    """ep_0/cam/ of three 16x16 PNG frames and (``odd``) a fourth, 10x10; ep_1 as the npy fixture."""
    from PIL import Image

    _rec(w)
    d = w / "rec" / "ep_0"
    (d / "cam.npy").unlink()
    (d / "cam").mkdir()
    for t in range(4):
        n = 10 if odd and t == 3 else 16
        Image.fromarray(np.full((n, n, 3), 9 * t, np.uint8)).save(d / "cam" / f"{t}.png")


def _zero_columns(w):
    rec = _rec(w)
    for e, T in enumerate((4, 5)):
        np.save(rec / f"ep_{e}" / "actions.npy", np.zeros((T, 0), np.float32))


def _only_a_clock(w):
    rec = _rec(w)
    p = rec / "ep_0" / "actions.npy"
    p.unlink()
    p.with_suffix(".csv").write_text("timestamp\n" + "".join(f"{t / 10}\n" for t in range(4)))


# ---- hdf5: robomimic layout, demo_0 and demo_1 --------------------------------------------------------------------
def _hdf5(fn):
    def setup(w):
        import h5py

        import fixtures_formats as F

        F.make_robomimic(w / "demo.hdf5", lengths=(4, 5))
        with h5py.File(w / "demo.hdf5", "r+") as f:
            fn(f, h5py)
    return setup


def _demo_a_dataset(f, h5py):
    del f["data/demo_1"]
    f["data/demo_1"] = np.zeros(3)


def _external_missing(f, h5py):
    del f["data/demo_1"]
    f["data/demo_1"] = h5py.ExternalLink("missing.hdf5", "/data/demo_0")


def _external_missing_camera(f, h5py):
    del f["data/demo_1/obs/agentview_image"]
    f["data/demo_1/obs/agentview_image"] = h5py.ExternalLink("missing.hdf5", "/frames")


def _soft_cycle(f, h5py):
    del f["data/demo_1"]
    f["data/demo_1"] = h5py.SoftLink("/data/demo_2")
    f["data/demo_2"] = h5py.SoftLink("/data/demo_1")


def _soft_dangling(f, h5py):
    del f["data/demo_1/actions"]
    f["data/demo_1/actions"] = h5py.SoftLink("/nowhere")


# ---- zarr: a Diffusion Policy replay buffer (dp.zarr) or a copy of the toy store (bad) -----------------------------
def _dp(w):
    import fixtures_formats as F

    F.make_dp_zarr(w / "dp.zarr", lengths=(6, 5), keys=("img",))
    return w / "dp.zarr"


def _store(w):
    shutil.copytree(w / "toy", w / "bad")
    return w / "bad"


def _codec(make, array="data/img", codec=None):
    def setup(w):
        p = make(w) / array / ".zarray"
        meta = json.loads(p.read_text())
        meta["compressor"] = codec or {"id": "imagecodecs_jpeg2k", "level": 50}   # Diffusion Policy's real data
        p.write_text(json.dumps(meta))
    return setup


def _text(make, rel, text):
    def setup(w):
        (make(w) / rel).write_text(text)
    return setup


JP2K = "/.zarray: compressor 'imagecodecs_jpeg2k' is not installed"

CASES = [
    # ---- import video -------------------------------------------------------------------------------------------
    Case("import-video-junk-npy-in-an-episode-folder", ["import", "video", "{w}/rec", *IMP],
         setup=_rec_with("notes.npy", lambda p: p.write_bytes(b"my notes, not an array")),
         says="ep_0/notes.npy: not a .npy file", after=_nothing_written()),
    Case("import-video-object-npy-in-an-episode-folder", ["import", "video", "{w}/rec", *IMP],
         setup=_rec_with("meta.npy", _object_npy), says="ep_0/meta.npy: an array of python objects",
         after=_nothing_written()),
    Case("import-video-object-npy-in-a-later-episode-folder", ["import", "video", "{w}/rec", *IMP],
         setup=_rec_with("meta.npy", _object_npy, episode=1), says="ep_1/meta.npy: an array of python objects",
         after=_nothing_written()),
    Case("import-video-object-npy-beside-the-cameras-named", ["import", "video", "{w}/rec", "--cameras", "cam", *IMP],
         setup=_rec_with("meta.npy", _object_npy), code=0, after=_imported),     # --cameras: only their files read
    Case("import-video-object-npy-as-the-actions", ["import", "video", "{w}/rec", *IMP],
         setup=_rec_with("actions.npy", _object_npy, episode=1), says="ep_1/actions.npy: an array of python objects",
         after=_nothing_written()),
    Case("import-video-a-10x10-png-among-16x16-frames", ["import", "video", "{w}/rec", *IMP], setup=_png_folder,
         says="ep_0/cam/3.png: a 10x10 image, but 0.png is 16x16", after=_nothing_written()),
    Case("import-video-a-10x10-png-among-16x16-frames-resized", ["import", "video", "{w}/rec", "--image-size", "16",
                                                                  *IMP], setup=_png_folder, code=0, after=_imported),
    Case("import-video-actions-of-0-columns", ["import", "video", "{w}/rec", *IMP], setup=_zero_columns,
         says="ep_0/actions.npy: shape (4, 0), rows of no values", after=_nothing_written()),
    Case("import-video-actions-csv-of-only-a-clock", ["import", "video", "{w}/rec", *IMP], setup=_only_a_clock,
         says="ep_0/actions.csv: shape (4, 0)", after=_nothing_written()),
    # ---- import hdf5 --------------------------------------------------------------------------------------------
    Case("import-hdf5-demo-is-a-dataset", ["import", "hdf5", "{w}/demo.hdf5", *IMP], setup=_hdf5(_demo_a_dataset),
         says="demo.hdf5:/data/demo_1: a dataset (shape (3,), float64), not a demo group", after=_nothing_written()),
    Case("import-hdf5-external-link-to-a-missing-file", ["import", "hdf5", "{w}/demo.hdf5", *IMP],
         setup=_hdf5(_external_missing), says="/data/demo_1: an external link to missing.hdf5:/data/demo_0",
         after=_nothing_written()),
    Case("import-hdf5-camera-an-external-link-to-a-missing-file", ["import", "hdf5", "{w}/demo.hdf5", *IMP],
         setup=_hdf5(_external_missing_camera), says="/data/demo_1/obs/agentview_image: an external link",
         after=_nothing_written()),
    Case("import-hdf5-soft-link-cycle", ["import", "hdf5", "{w}/demo.hdf5", *IMP], setup=_hdf5(_soft_cycle),
         says="/data/demo_1: a soft link to /data/demo_2 that leads back to itself (a link cycle)",
         after=_nothing_written()),
    Case("import-hdf5-dangling-soft-link", ["import", "hdf5", "{w}/demo.hdf5", *IMP], setup=_hdf5(_soft_dangling),
         says="/data/demo_1/actions: a soft link to /nowhere, which does not resolve", after=_nothing_written()),
    # ---- import zarr / pretrain --data: a codec not installed, metadata that is not JSON --------------------------
    Case("import-zarr-copy-codec-not-installed", ["import", "zarr", "{w}/dp.zarr", *IMP], setup=_codec(_dp),
         says="dp.zarr/data/img" + JP2K, after=_nothing_written()),
    Case("import-zarr-validate-codec-not-installed", ["import", "zarr", "{w}/dp.zarr"], setup=_codec(_dp),
         says="dp.zarr/data/img" + JP2K),
    Case("pretrain-data-codec-not-installed", [*PT, "--data", "{w}/bad"], setup=_codec(_store),
         says="bad/data/img" + JP2K, after=_nothing_written()),
    Case("train-policy-data-action-filter-not-installed",
         ["train-policy", "--encoder", "state", "--data", "{w}/bad", "--policy", "knn", "--env", "toy", "--out",
          "{w}/p", "--no-progress"], setup=_codec(_store, "data/action", {"id": "no_such_codec"}),
         says="bad/data/action/.zarray: compressor 'no_such_codec' is not installed", after=_nothing_written("p")),
    Case("import-zarr-copy-zattrs-not-json", ["import", "zarr", "{w}/dp.zarr", *IMP],
         setup=_text(_dp, ".zattrs", "{not json"), says="dp.zarr/.zattrs: not JSON", after=_nothing_written()),
    Case("import-zarr-validate-array-zattrs-not-json", ["import", "zarr", "{w}/dp.zarr"],
         setup=_text(_dp, "data/img/.zattrs", "{not json"), says="dp.zarr/data/img/.zattrs: not JSON"),
    Case("pretrain-data-zattrs-not-json", [*PT, "--data", "{w}/bad"], setup=_text(_store, ".zattrs", "{not json"),
         says="bad/.zattrs: not JSON", after=_nothing_written()),
    Case("pretrain-data-zattrs-a-list", [*PT, "--data", "{w}/bad"], setup=_text(_store, ".zattrs", "[1, 2]"),
         says="bad/.zattrs: a JSON list, expected an object", after=_nothing_written()),
    Case("pretrain-data-episode-ends-zattrs-not-utf8", [*PT, "--data", "{w}/bad"],
         setup=lambda w: (_store(w) / "meta/episode_ends/.zattrs").write_bytes(b"\xff\xfe{"),
         says="bad/meta/episode_ends/.zattrs: not JSON", after=_nothing_written()),
]
