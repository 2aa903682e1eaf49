"""Importers: round trips through every supported layout, and the malformed-input cases."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow")
pytest.importorskip("av")
pytest.importorskip("h5py")

import fixtures_formats as F  # noqa: E402

from dynamo import DynamoError  # noqa: E402
from dynamo.cli import main  # noqa: E402
from dynamo.data.formats import import_dataset  # noqa: E402
from dynamo.data.store import EpisodeStore  # noqa: E402

VIDEO_TOL = 6.0  # mean |diff| in 8-bit levels for yuv420p video of smooth images (measured ~3.6)


def nothing_left(out: Path) -> bool:
    return not out.exists() and not out.with_name(out.name + ".partial").exists()


def check_round_trip(store: EpisodeStore, eps, lossy_views=(), state=True):
    assert store.n_episodes == len(eps)
    assert list(store.episode_lengths) == [len(ep["action"]) for ep in eps]
    for e, ep in enumerate(eps):
        got = store.episode(e)
        assert got["frames"].shape == ep["frames"].shape and got["frames"].dtype == np.uint8
        for v in range(ep["frames"].shape[1]):
            d = np.abs(got["frames"][:, v].astype(np.int16) - ep["frames"][:, v])
            if v in lossy_views:
                per_frame = d.reshape(len(d), -1).mean(1)
                assert per_frame.max() < VIDEO_TOL, (e, v, per_frame)
            else:
                assert d.max() == 0, (e, v)
        np.testing.assert_array_equal(got["action"], ep["action"])
        if state:
            np.testing.assert_array_equal(got["state"], ep["state"])


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("formats")


# ---- round trips -----------------------------------------------------------------------------------
def test_lerobot_v21_video(root):
    eps = F.make_lerobot_v21(root / "v21")
    store = import_dataset("lerobot", root / "v21", root / "v21.out", progress=False)
    check_round_trip(store, eps, lossy_views=(0, 1))
    assert store.attrs["cameras"] == F.CAMS and store.attrs["fps"] == F.FPS
    assert store.attrs["codebase_version"] == "v2.1"


def test_lerobot_v21_images_in_parquet(root):
    eps = F.make_lerobot_v21(root / "v21img", image_dtype="image")
    check_round_trip(import_dataset("lerobot", root / "v21img", root / "v21img.out", progress=False), eps)


def test_lerobot_v30_packed_av1(root):
    """v3.0: 3 episodes in 2 data files and 2 AV1 mp4s per camera, found through meta/episodes offsets."""
    eps = F.make_lerobot_v30(root / "v30", codec="libsvtav1")
    store = import_dataset("lerobot", root / "v30", root / "v30.out", progress=False)
    check_round_trip(store, eps, lossy_views=(0, 1))
    assert store.attrs["codebase_version"] == "v3.0"


def test_lerobot_v30_images_in_parquet_and_camera_choice(root):
    eps = F.make_lerobot_v30(root / "v30img", image_dtype="image")
    # short camera names, reversed order: view 0 is the wrist camera
    store = import_dataset("lerobot", root / "v30img", root / "v30img.out", cameras="wrist,top", progress=False)
    assert store.attrs["cameras"] == ["observation.images.wrist", "observation.images.top"]
    check_round_trip(store, [dict(ep, frames=ep["frames"][:, ::-1]) for ep in eps])


def test_robomimic(root):
    eps = F.make_robomimic(root / "lift.hdf5")
    store = import_dataset("hdf5", root / "lift.hdf5", root / "lift.out", progress=False)
    check_round_trip(store, eps)  # default state: data/demo_n/states
    assert store.attrs["cameras"] == ["agentview_image", "robot0_eye_in_hand_image"]
    s2 = import_dataset("hdf5", root / "lift.hdf5", root / "lift2.out", cameras="robot0_eye_in_hand",
                        state_key="robot0_eef_pos,robot0_gripper_qpos", progress=False)
    np.testing.assert_array_equal(s2.episode(1)["state"], eps[1]["state"])
    np.testing.assert_array_equal(s2.episode(1)["frames"][:, 0], eps[1]["frames"][:, 1])


def test_libero_folder_of_files(root):
    """LIBERO: one file per task, obs/<cam>_rgb; a folder imports every file in name order."""
    d = root / "libero"
    d.mkdir()
    a = F.make_robomimic(d / "task_a_demo.hdf5", lengths=(6, 5), cams=("agentview", "eye_in_hand"), suffix="_rgb", seed=7)
    b = F.make_robomimic(d / "task_b_demo.hdf5", lengths=(7,), cams=("agentview", "eye_in_hand"), suffix="_rgb", seed=8)
    store = import_dataset("hdf5", d, root / "libero.out", cameras="agentview,eye_in_hand", progress=False)
    check_round_trip(store, a + b)


def test_minari_drops_final_observation(root):
    eps = F.make_minari(root / "minari")
    store = import_dataset("hdf5", root / "minari", root / "minari.out", progress=False)
    check_round_trip(store, eps)  # state: observations/agent_pos (the non-image observation)


def test_d4rl_episodes_from_terminals_and_timeouts(root):
    eps = F.make_d4rl(root / "d4rl.hdf5")
    store = import_dataset("hdf5", root / "d4rl.hdf5", root / "d4rl.out", state_key="infos/qpos", progress=False)
    check_round_trip(store, eps)


def test_video_folder(root):
    eps = F.make_video_folder(root / "rec")
    store = import_dataset("video", root / "rec", root / "rec.out", progress=False)
    assert store.attrs["cameras"] == ["front", "wrist"]
    check_round_trip(store, eps, lossy_views=(0,))  # front.mp4 lossy, wrist/ PNGs exact; episode 1 from CSV


def test_zarr_validates_in_place_without_copy(root, capsys):
    eps = F.make_dp_zarr(root / "dp.zarr", keys=("img",))
    before = sorted(p.relative_to(root) for p in (root / "dp.zarr").rglob("*"))
    assert main(["import", "zarr", str(root / "dp.zarr"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info == {**info, "episodes": 3, "steps": 25, "views": ["img"], "copied": False}
    assert sorted(p.relative_to(root) for p in (root / "dp.zarr").rglob("*")) == before  # nothing written
    store = EpisodeStore(root / "dp.zarr")
    np.testing.assert_array_equal(store.episode(2)["frames"], eps[2]["frames"])


def test_zarr_copy_with_real_world_keys(root):
    """Diffusion Policy real-world keys (camera_0, robot_eef_pose) -> our layout."""
    eps = F.make_dp_zarr(root / "real.zarr", float_img=True)
    with pytest.raises(DynamoError, match="float32"):  # Push-T style float images do not open as they are
        from dynamo.data.formats.zarr_dp import validate

        validate(root / "real.zarr")
    store = import_dataset("zarr", root / "real.zarr", root / "real.out", cameras="camera_0,camera_1",
                           state_key="robot_eef_pose", progress=False)
    check_round_trip(store, eps)
    assert store.views == ["img", "img_1"]


def test_image_size_resizes_with_pil_bilinear(root):
    from PIL import Image

    eps = F.make_robomimic(root / "rs.hdf5", lengths=(4,))
    store = import_dataset("hdf5", root / "rs.hdf5", root / "rs.out", image_size="16x20", progress=False)
    assert store.image_shape == (16, 20)
    want = np.asarray(Image.fromarray(eps[0]["frames"][2, 1]).resize((20, 16), Image.BILINEAR))
    np.testing.assert_array_equal(store.episode(0)["frames"][2, 1], want)


def test_cli_import_and_json(root, capsys):
    F.make_video_folder(root / "cli_rec", lengths=(5, 6))
    out = root / "cli.out"
    rc = main(["import", "video", str(root / "cli_rec"), "--out", str(out), "--cameras", "wrist",
               "--image-size", "24", "--no-progress", "--json"])
    assert rc == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["episodes"] == 2 and info["steps"] == 11 and info["image_size"] == [24, 24]
    assert info["cameras"] == ["wrist"] and info["action_dim"] == 3 and info["state_dim"] == 5
    # an existing output is refused, and --overwrite replaces it
    assert main(["import", "video", str(root / "cli_rec"), "--out", str(out), "--no-progress"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["import", "video", str(root / "cli_rec"), "--out", str(out), "--no-progress", "--overwrite"]) == 0


# ---- malformed input: one clear error naming file and field, nothing left at --out -----------------
def _fails(fmt, src, out, match, **kw):
    with pytest.raises(DynamoError, match=match) as e:
        import_dataset(fmt, src, out, progress=False, **kw)
    assert nothing_left(out), "partial output left behind"
    assert "\n" not in str(e.value)
    return str(e.value)


def test_missing_info_json(root):
    d = root / "noinfo"
    shutil.copytree(root / "v21", d) if (root / "v21").exists() else F.make_lerobot_v21(d)
    (d / "meta" / "info.json").unlink()
    _fails("lerobot", d, root / "noinfo.out", r"meta/info\.json: missing")


def test_camera_not_there(root):
    if not (root / "v21img").exists():
        F.make_lerobot_v21(root / "v21img", image_dtype="image")
    _fails("lerobot", root / "v21img", root / "c1.out", r"info\.json: features has no camera 'side'", cameras="side")
    if not (root / "lift.hdf5").exists():
        F.make_robomimic(root / "lift.hdf5")
    _fails("hdf5", root / "lift.hdf5", root / "c2.out", r"demo_0: camera 'side' is not there", cameras="side")
    F.make_video_folder(root / "rec_c", lengths=(4, 5))
    shutil.rmtree(root / "rec_c" / "episode_1" / "wrist")  # the second episode lacks a camera
    _fails("video", root / "rec_c", root / "c3.out", r"episode_1: camera 'wrist' is not there")


def test_missing_action_key(root):
    if not (root / "v21img").exists():
        F.make_lerobot_v21(root / "v21img", image_dtype="image")
    _fails("lerobot", root / "v21img", root / "k.out", r"features has no 'act'", action_key="act")


def test_mismatched_lengths_hdf5(root):
    import h5py

    F.make_robomimic(root / "bad.hdf5", lengths=(5, 6, 7))
    with h5py.File(root / "bad.hdf5", "r+") as f:  # the last demo's camera is one frame short
        x = f["data/demo_2/obs/agentview_image"][:-1]
        del f["data/demo_2/obs/agentview_image"]
        f["data/demo_2/obs/agentview_image"] = x
    msg = _fails("hdf5", root / "bad.hdf5", root / "bad.out", r"demo_2/obs/agentview_image: 6 rows, but 'actions' has 7")
    assert "bad.hdf5" in msg


def test_mismatched_lengths_video_folder(root):
    F.make_video_folder(root / "rec_len", lengths=(4, 5))
    np.save(root / "rec_len" / "episode_1" / "states.npy", np.zeros((3, 5), np.float32))
    _fails("video", root / "rec_len", root / "len.out", r"episode_1/states\.npy: 3 rows but camera 'front' has 5 frames")


def test_lerobot_video_shorter_than_table(root):
    d = root / "short"
    F.make_lerobot_v21(d, lengths=(6, 8))
    ep = F.make_episodes([8], n_views=1)[0]
    F.write_mp4(d / "videos/chunk-000/observation.images.wrist/episode_000001.mp4", ep["frames"][:5, 0], F.FPS)
    _fails("lerobot", d, root / "short.out", r"episode_000001\.mp4: no frame at t=0\.5")


def test_unreadable_video(root):
    d = root / "garbage"
    F.make_video_folder(d, lengths=(4, 5))
    (d / "episode_1" / "front.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 this is not a video" * 10)
    _fails("video", d, root / "garbage.out", r"episode_1/front\.mp4: unreadable video")


def test_lerobot_v30_missing_offsets(root):
    import pyarrow.parquet as pq

    d = root / "v30bad"
    F.make_lerobot_v30(d, lengths=(4, 5), files=((0, 1),))
    p = d / "meta/episodes/chunk-000/file-000.parquet"
    t = pq.read_table(p)
    pq.write_table(t.drop(["videos/observation.images.top/from_timestamp"]), p)
    _fails("lerobot", d, root / "v30bad.out", r"file-000\.parquet: no column 'videos/observation\.images\.top/from_timestamp'")


def test_cameras_of_different_sizes_are_resized_to_the_largest(root, capsys):
    """Issue 13: cameras of different sizes no longer need --image-size: every camera is resized to the largest
    one's size, with one line saying so; --image-size still chooses."""
    import h5py

    p = root / "sizes.hdf5"
    F.make_robomimic(p, lengths=(4,))
    with h5py.File(p, "r+") as f:
        small = np.random.default_rng(0).integers(0, 255, (4, 16, 16, 3), dtype=np.uint8)
        del f["data/demo_0/obs/robot0_eye_in_hand_image"]
        f["data/demo_0/obs/robot0_eye_in_hand_image"] = small
        big = f["data/demo_0/obs/agentview_image"][:]
    capsys.readouterr()
    s = import_dataset("hdf5", p, root / "sizes.out", progress=False)
    err = [ln for ln in capsys.readouterr().err.splitlines() if "note" in ln]
    assert len(err) == 1 and f"largest, {F.H}x{F.W}" in err[0]
    assert s.image_shape == (F.H, F.W) and s.attrs["image_size"] == [F.H, F.W]
    from dynamo.data.images import resize_frames

    np.testing.assert_array_equal(s.frames(0, 4)[:, 0], big)
    np.testing.assert_array_equal(s.frames(0, 4)[:, 1], resize_frames(small, (F.H, F.W)))
    assert import_dataset("hdf5", p, root / "sizes16.out", image_size=16, progress=False).image_shape == (16, 16)


def test_lerobot_cameras_64_and_48_resized_to_64_intact(root, capsys):
    """A LeRobot dataset with a 64x64 and a 48x48 camera imports by default: frames of the 64 camera, states and
    actions come through bit for bit, the 48 camera is resized to 64x64, and one line says so."""
    from dynamo.data.images import resize_frames

    eps = F.make_lerobot_v21(root / "lr_sizes", lengths=(5, 4), image_dtype="image", sizes=[(64, 64), (48, 48)])
    capsys.readouterr()
    assert main(["import", "lerobot", str(root / "lr_sizes"), "--out", str(root / "lr_sizes.out"), "--no-progress"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "resized to the largest, 64x64" in err[0] and "48x48" in err[0], err
    s = EpisodeStore(root / "lr_sizes.out")
    assert s.image_shape == (64, 64) and s.n_episodes == 2
    for e, ep in enumerate(eps):
        got = s.episode(e)
        np.testing.assert_array_equal(got["frames"][:, 0], ep["views"][0])
        np.testing.assert_array_equal(got["frames"][:, 1], resize_frames(ep["views"][1], (64, 64)))
        np.testing.assert_array_equal(got["action"], ep["action"])
        np.testing.assert_array_equal(got["state"], ep["state"])


def test_cli_error_is_one_line_exit_2(root, capsys):
    rc = main(["import", "lerobot", str(root / "nowhere"), "--out", str(root / "nowhere.out")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{root / 'nowhere'}: no such folder" in err
    assert nothing_left(root / "nowhere.out")


def test_hdf5_without_images_or_unknown_layout(root):
    import h5py

    p = root / "states_only.hdf5"
    with h5py.File(p, "w") as f:  # D4RL locomotion: state observations only
        f["observations"] = np.zeros((10, 17), np.float32)
        f["actions"] = np.zeros((10, 6), np.float32)
        f["terminals"] = np.zeros(10, bool)
    _fails("hdf5", p, root / "so.out", r"states_only\.hdf5.*no image observations")
    q = root / "odd.hdf5"
    with h5py.File(q, "w") as f:
        f["foo"] = np.zeros(3)
    _fails("hdf5", q, root / "odd.out", r"odd\.hdf5: unknown HDF5 layout")


def test_video_folder_nested_tasks_arrays_and_state_files(root):
    """The DynaMo LIBERO release's tree: SRC/<task>/<demo>/{<cam>.mp4, <cam>.npy frames, *.npy tables}."""
    import torch

    src = root / "nested"
    eps = F.make_episodes([5, 6, 4], n_views=2, seed=9)
    for e, ep in enumerate(eps):
        d = src / f"task_{e // 2}" / f"demo_{e % 2}"
        d.mkdir(parents=True)
        F.write_mp4(d / "agentview_image.mp4", ep["frames"][:, 0])             # lossy copy ...
        np.save(d / "agentview_image.npy", ep["frames"][:, 0])                 # ... and lossless: this one wins
        torch.save(torch.from_numpy(ep["frames"][:, 1].copy()), d / "robot0_eye_in_hand_image.pth")
        np.save(d / "actions.npy", ep["action"])
        np.save(d / "robot0_joint_pos.npy", ep["state"][:, :2])
        np.save(d / "robot0_eef.npy", ep["state"][:, 2:])
    store = import_dataset("video", src, root / "nested.out", state_key="robot0_joint_pos,robot0_eef", progress=False)
    assert store.attrs["cameras"] == ["agentview_image", "robot0_eye_in_hand_image"]
    check_round_trip(store, eps)  # exact: the arrays were used, states concatenated in the order given


def test_image_size_applies_while_decoding_video(root):
    from PIL import Image

    eps = F.make_video_folder(root / "rec_rs", lengths=(6,))
    store = import_dataset("video", root / "rec_rs", root / "rec_rs.out", image_size="16x24", progress=False)
    assert store.image_shape == (16, 24)
    got = store.episode(0)["frames"]
    want = np.asarray(Image.fromarray(eps[0]["frames"][3, 1]).resize((24, 16), Image.BILINEAR))
    np.testing.assert_array_equal(got[3, 1], want)  # PNG camera: exact
    want0 = np.stack([np.asarray(Image.fromarray(f).resize((24, 16), Image.BILINEAR)) for f in eps[0]["frames"][:, 0]])
    assert np.abs(got[:, 0].astype(int) - want0).mean() < VIDEO_TOL  # video camera: codec tolerance


def _timed_recording(d: Path):
    """One episode: a 30 Hz camera (mp4 clock), a 60 Hz action log (CSV time column), a 30 Hz state log
    with its own _timestamps file; action row k holds its own time, so alignment is checkable."""
    d.mkdir(parents=True)
    frames = F.smooth_frames(12, 11)
    F.write_mp4(d / "front.mp4", frames, fps=30)
    t_act = [float(x) for x in np.arange(24) / 60]
    (d / "actions.csv").write_text("t,a0,a1\n" + "".join(f"{t!r},{t!r},{-t!r}\n" for t in t_act))
    np.save(d / "states.npy", np.arange(12, dtype=np.float32)[:, None])
    np.save(d / "states_timestamps.npy", np.arange(12) / 30 - 0.001)
    return frames


def test_video_folder_aligns_streams_by_timestamps(root):
    frames = _timed_recording(root / "timed" / "ep0")
    store = import_dataset("video", root / "timed", root / "timed.out", progress=False)
    ep = store.episode(0)
    assert len(ep["action"]) == 12  # the camera's clock is the episode's: one step per frame
    np.testing.assert_allclose(ep["action"][:, 0], np.arange(12) / 30, atol=1e-6)  # 60 Hz row nearest each frame
    np.testing.assert_array_equal(ep["state"][:, 0], np.arange(12))
    assert np.abs(ep["frames"][:, 0].astype(int) - frames).mean() < VIDEO_TOL

    sub = import_dataset("video", root / "timed", root / "timed10.out", fps=10, progress=False)
    ep = sub.episode(0)
    np.testing.assert_allclose(ep["action"][:, 0], [0.0, 0.1, 0.2, 0.3], atol=1e-6)
    np.testing.assert_array_equal(ep["state"][:, 0], [0, 3, 6, 9])
    assert sub.attrs["fps"] == 10


def test_lerobot_fps_and_every(root):
    eps = F.make_lerobot_v21(root / "v21fps", lengths=(8, 7), image_dtype="image")
    half = [{k: v[::2] for k, v in ep.items()} for ep in eps]
    s1 = import_dataset("lerobot", root / "v21fps", root / "v21fps.out", fps=F.FPS / 2, progress=False)
    check_round_trip(s1, half)
    assert s1.attrs["fps"] == F.FPS / 2 and s1.attrs["source_fps"] == F.FPS
    s2 = import_dataset("lerobot", root / "v21fps", root / "v21ev.out", every=2, progress=False)
    check_round_trip(s2, half)
    assert s2.attrs["fps"] == F.FPS / 2 and s2.attrs["every"] == 2


def test_fps_needs_timestamps(root):
    if not (root / "lift.hdf5").exists():
        F.make_robomimic(root / "lift.hdf5")
    _fails("hdf5", root / "lift.hdf5", root / "fps.out", r"--fps: hdf5 datasets carry no timestamps.*--every", fps=5)


def test_untimed_streams_of_different_lengths_fail(root):
    d = root / "untimed" / "ep0"
    _timed_recording(d)
    (d / "states_timestamps.npy").unlink()
    np.save(d / "states.npy", np.zeros((20, 1), np.float32))
    _fails("video", root / "untimed", root / "untimed.out", r"states\.npy: 20 rows but camera 'front' has 12 frames")


def test_zarr_zip_validates_and_copies(root):
    import zarr

    eps = F.make_dp_zarr(root / "z.zarr", keys=("img",))
    zs = zarr.ZipStore(str(root / "z.zarr.zip"), mode="w")
    zarr.copy_store(zarr.open_group(str(root / "z.zarr"), mode="r").store, zs)
    zs.close()
    from dynamo.data.formats.zarr_dp import validate

    assert validate(root / "z.zarr.zip")["episodes"] == 3
    check_round_trip(import_dataset("zarr", root / "z.zarr.zip", root / "z.out", progress=False), eps, state=False)


def test_interrupted_or_failed_overwrite_keeps_old_output(root, monkeypatch):
    import dynamo.data.formats.hdf5 as H

    F.make_robomimic(root / "ok.hdf5", lengths=(4, 5, 6))
    out = root / "keep.out"
    first = import_dataset("hdf5", root / "ok.hdf5", out, progress=False)
    n = first.n_steps
    real_iter = H.HDF5Source.__iter__

    def interrupted(self):
        for i, ep in enumerate(real_iter(self)):
            if i == 1:
                raise KeyboardInterrupt
            yield ep

    monkeypatch.setattr(H.HDF5Source, "__iter__", interrupted)
    with pytest.raises(KeyboardInterrupt):
        import_dataset("hdf5", root / "ok.hdf5", out, overwrite=True, progress=False)
    assert EpisodeStore(out).n_steps == n  # the old store is untouched ...
    assert not out.with_name(out.name + ".partial").exists()  # ... and the partial one is gone
