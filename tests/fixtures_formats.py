"""Small datasets in the exact on-disk schemas of LeRobot v2.1 / v3.0, Diffusion Policy zarr, robomimic /
LIBERO / Minari / D4RL HDF5 and a folder of recordings, written with the real writers (pyarrow, av,
h5py, zarr). Each maker returns the ground truth it wrote: a list of episodes, each
{"frames": (T, V, H, W, 3) uint8, "action": (T, da), "state": (T, ds)}.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

H, W = 32, 48  # even sizes: yuv420p video needs them


def smooth_frames(T: int, seed: int, h: int | None = None, w: int | None = None) -> np.ndarray:
    """(T, h, w, 3) uint8 smooth colour gradients drifting over time (codec-friendly, distinct per frame)."""
    h, w = h or H, w or W
    rng = np.random.default_rng(seed)
    yy, xx = np.meshgrid(np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    phase = rng.uniform(0, 2 * np.pi, size=3)
    out = np.empty((T, h, w, 3), dtype=np.uint8)
    for t in range(T):
        for c in range(3):
            v = 0.5 + 0.35 * np.sin(2.0 * np.pi * (0.7 * xx + 0.5 * yy) + phase[c] + 0.25 * t)
            out[t, :, :, c] = np.clip(v * 255, 0, 255).astype(np.uint8)
    return out


def make_episodes(lengths, n_views=2, da=3, ds=5, seed=0, h=None, w=None) -> list[dict]:
    eps = []
    for e, T in enumerate(lengths):
        rng = np.random.default_rng(seed * 1000 + e)
        frames = np.stack([smooth_frames(T, seed * 100 + e * 10 + v, h, w) for v in range(n_views)], axis=1)
        eps.append({
            "frames": frames,
            "action": rng.normal(size=(T, da)).astype(np.float32),
            "state": rng.normal(size=(T, ds)).astype(np.float32),
        })
    return eps


def write_mp4(path, frames: np.ndarray, fps: int = 10, codec: str = "libx264"):
    """(T, H, W, 3) uint8 -> an mp4 with yuv420p frames at pts 0, 1, 2, ... / fps (GOP 2, like LeRobot)."""
    import av

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=fps)
        s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
        s.options = {"g": "2", "crf": "12"} if codec == "libx264" else {"g": "2"}
        for i, f in enumerate(frames):
            vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")
            vf.pts = i
            for pkt in s.encode(vf):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)


def _png(img: np.ndarray) -> bytes:
    from PIL import Image

    b = io.BytesIO()
    Image.fromarray(img).save(b, format="PNG")
    return b.getvalue()


def _features(cams, da, ds, fps, image_dtype, sizes=None):
    sizes = sizes or [(H, W)] * len(cams)
    f = {c: {"dtype": image_dtype, "shape": [h, w, 3], "names": ["height", "width", "channels"]}
         for c, (h, w) in zip(cams, sizes)}
    f["action"] = {"dtype": "float32", "shape": [da], "names": [f"a{i}" for i in range(da)]}
    f["observation.state"] = {"dtype": "float32", "shape": [ds], "names": [f"s{i}" for i in range(ds)]}
    for k in ("timestamp",):
        f[k] = {"dtype": "float32", "shape": [1], "names": None}
    for k in ("frame_index", "episode_index", "index", "task_index"):
        f[k] = {"dtype": "int64", "shape": [1], "names": None}
    return f


def _task_list(tasks, n):
    """Per-episode task strings (default: every episode "push") and the unique ones in order of first use."""
    per = list(tasks) if tasks is not None else ["push"] * n
    return per, list(dict.fromkeys(per))


def _rows_table(ep, e, start_index, cams, image_dtype, task_index=0):
    import pyarrow as pa

    T, da = ep["action"].shape
    ds = ep["state"].shape[1]
    cols = {
        "action": pa.FixedSizeListArray.from_arrays(pa.array(ep["action"].reshape(-1)), da),
        "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(ep["state"].reshape(-1)), ds),
        "timestamp": pa.array(np.arange(T, dtype=np.float32) / FPS),
        "frame_index": pa.array(np.arange(T, dtype=np.int64)),
        "episode_index": pa.array(np.full(T, e, dtype=np.int64)),
        "index": pa.array(np.arange(start_index, start_index + T, dtype=np.int64)),
        "task_index": pa.array(np.full(T, task_index, dtype=np.int64)),
    }
    if image_dtype == "image":  # HF datasets Image feature: struct {bytes, path}
        for v, c in enumerate(cams):
            cols[c] = pa.array([{"bytes": _png(view(ep, v)[t]), "path": f"frame_{t:06d}.png"} for t in range(T)],
                               type=pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    return pa.table(cols)


FPS = 10
CAMS = ["observation.images.top", "observation.images.wrist"]


def view(ep: dict, v: int) -> np.ndarray:
    """Camera ``v`` of an episode: ep["views"][v] where cameras differ in size, else ep["frames"][:, v]."""
    return ep["views"][v] if "views" in ep else ep["frames"][:, v]


def make_lerobot_v21(root, lengths=(12, 9, 15), image_dtype="video", seed=0, codec="libx264", sizes=None,
                     tasks=None) -> list[dict]:
    """LeRobot v2.1: data/chunk-000/episode_000000.parquet, videos/chunk-000/<key>/episode_000000.mp4.
    ``sizes`` [(h, w) per camera]: cameras of different sizes (each episode then has "views", not "frames").
    ``tasks``: each episode's task string (default "push" for all), in meta/tasks.jsonl, episodes.jsonl, task_index."""
    import pyarrow.parquet as pq

    root = Path(root)
    eps = make_episodes(lengths, n_views=len(CAMS), seed=seed)
    if sizes:
        for e, ep in enumerate(eps):
            ep["views"] = [smooth_frames(len(ep["action"]), seed * 100 + e * 10 + v, h, w) for v, (h, w) in enumerate(sizes)]
            del ep["frames"]
    info = {
        "codebase_version": "v2.1", "robot_type": "test", "total_episodes": len(eps), "total_frames": int(sum(lengths)),
        "total_tasks": 1, "total_videos": len(eps) * len(CAMS) if image_dtype == "video" else 0, "total_chunks": 1,
        "chunks_size": 1000, "fps": FPS, "splits": {"train": f"0:{len(eps)}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4" if image_dtype == "video" else None,
        "features": _features(CAMS, eps[0]["action"].shape[1], eps[0]["state"].shape[1], FPS, image_dtype, sizes),
    }
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    per, uniq = _task_list(tasks, len(eps))
    info["total_tasks"] = len(uniq)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    (root / "meta" / "tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n"
                                                       for i, t in enumerate(uniq)))
    (root / "meta" / "episodes.jsonl").write_text(
        "".join(json.dumps({"episode_index": e, "tasks": [per[e]], "length": int(T)}) + "\n" for e, T in enumerate(lengths)))
    index = 0
    for e, ep in enumerate(eps):
        p = root / info["data_path"].format(episode_chunk=0, episode_index=e)
        p.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(_rows_table(ep, e, index, CAMS, image_dtype, uniq.index(per[e])), p)
        index += len(ep["action"])
        if image_dtype == "video":
            for v, c in enumerate(CAMS):
                write_mp4(root / info["video_path"].format(episode_chunk=0, video_key=c, episode_index=e), view(ep, v), FPS, codec)
    return eps


def make_lerobot_v30(root, lengths=(12, 9, 15), files=((0, 1), (2,)), image_dtype="video", seed=1,
                     codec="libx264", tasks=None, episode_tasks=True) -> list[dict]:
    """LeRobot v3.0: episodes packed into data/chunk-000/file-<k>.parquet and videos/<key>/chunk-000/file-<k>.mp4,
    ``files`` lists which episodes share a file; offsets in meta/episodes/chunk-000/file-000.parquet. ``tasks``: each
    episode's task (meta/tasks.parquet + task_index; in meta/episodes' ``tasks`` too unless not ``episode_tasks``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    eps = make_episodes(lengths, n_views=len(CAMS), seed=seed)
    info = {
        "codebase_version": "v3.0", "robot_type": "test", "total_episodes": len(eps), "total_frames": int(sum(lengths)),
        "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 500,
        "fps": FPS, "splits": {"train": f"0:{len(eps)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4" if image_dtype == "video" else None,
        "features": _features(CAMS, eps[0]["action"].shape[1], eps[0]["state"].shape[1], FPS, image_dtype),
    }
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    per, uniq = _task_list(tasks, len(eps))
    pq.write_table(pa.table({"task_index": list(range(len(uniq))), "task": uniq}), root / "meta" / "tasks.parquet")
    meta = []
    index = 0
    starts = np.concatenate([[0], np.cumsum(lengths)])
    for k, members in enumerate(files):
        tables, t0 = [], 0.0
        for e in members:
            ep = eps[e]
            T = len(ep["action"])
            tables.append(_rows_table(ep, e, int(starts[e]), CAMS, image_dtype, uniq.index(per[e])))
            row = {"episode_index": e, "tasks": [per[e]], "length": T, "data/chunk_index": 0, "data/file_index": k,
                   "dataset_from_index": int(starts[e]), "dataset_to_index": int(starts[e] + T),
                   "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            if image_dtype == "video":
                for c in CAMS:
                    row.update({f"videos/{c}/chunk_index": 0, f"videos/{c}/file_index": k,
                                f"videos/{c}/from_timestamp": t0, f"videos/{c}/to_timestamp": t0 + T / FPS})
            row["stats/action/mean"] = [float(x) for x in ep["action"].mean(0)]
            if not episode_tasks:
                del row["tasks"]
            meta.append(row)
            t0 += T / FPS
        p = root / info["data_path"].format(chunk_index=0, file_index=k)
        p.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(tables), p)
        if image_dtype == "video":
            for v, c in enumerate(CAMS):
                frames = np.concatenate([eps[e]["frames"][:, v] for e in members])
                write_mp4(root / info["video_path"].format(video_key=c, chunk_index=0, file_index=k), frames, FPS, codec)
        index += sum(lengths[e] for e in members)
    pq.write_table(pa.Table.from_pylist(meta), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    return eps


def make_robomimic(path, lengths=(10, 7, 12), cams=("agentview", "robot0_eye_in_hand"), suffix="_image", seed=2) -> list[dict]:
    """robomimic / LIBERO hdf5: data/demo_<n>/{actions, states, obs/<cam><suffix>, obs/robot0_eef_pos}."""
    import h5py

    eps = make_episodes(lengths, n_views=len(cams), seed=seed)
    with h5py.File(path, "w") as f:
        g = f.create_group("data")
        g.attrs["total"] = int(sum(lengths))
        g.attrs["env_args"] = json.dumps({"env_name": "Lift"})
        for e, ep in enumerate(eps):
            d = g.create_group(f"demo_{e}")
            d.attrs["num_samples"] = len(ep["action"])
            d["actions"] = ep["action"]
            d["states"] = ep["state"]
            d["rewards"] = np.zeros(len(ep["action"]))
            d["dones"] = np.zeros(len(ep["action"]), dtype=np.int64)
            for v, c in enumerate(cams):
                d[f"obs/{c}{suffix}"] = ep["frames"][:, v]
            d["obs/robot0_eef_pos"] = ep["state"][:, :3]
            d["obs/robot0_gripper_qpos"] = ep["state"][:, 3:5]
    return eps


def make_minari(root, lengths=(8, 11), seed=3) -> list[dict]:
    """Minari: <root>/data/main_data.hdf5 with episode_<n>/{observations/{pixels, agent_pos} (T+1 rows), actions (T)}."""
    import h5py

    eps = make_episodes(lengths, n_views=1, seed=seed)
    p = Path(root) / "data" / "main_data.hdf5"
    p.parent.mkdir(parents=True)
    with h5py.File(p, "w") as f:
        for e, ep in enumerate(eps):
            g = f.create_group(f"episode_{e}")
            g.attrs["id"] = e
            T = len(ep["action"])
            last = smooth_frames(1, 999 + e, *ep["frames"].shape[2:4])
            g["observations/pixels"] = np.concatenate([ep["frames"][:, 0], last])
            g["observations/agent_pos"] = np.concatenate([ep["state"], np.zeros((1, ep["state"].shape[1]), np.float32)])
            g["actions"] = ep["action"]
            g["rewards"] = np.zeros(T)
            g["terminations"] = np.zeros(T, dtype=bool)
            g["truncations"] = np.r_[np.zeros(T - 1, dtype=bool), True]
    return eps


def make_d4rl(path, lengths=(9, 6, 10), seed=4) -> list[dict]:
    """D4RL-style: flat observations (N, H, W, 3), actions, infos/qpos, terminals + timeouts marking ends."""
    import h5py

    eps = make_episodes(lengths, n_views=1, seed=seed)
    with h5py.File(path, "w") as f:
        f["observations"] = np.concatenate([ep["frames"][:, 0] for ep in eps])
        f["actions"] = np.concatenate([ep["action"] for ep in eps])
        f["infos/qpos"] = np.concatenate([ep["state"] for ep in eps])
        term, tout = [], []
        for e, ep in enumerate(eps):
            T = len(ep["action"])
            end = np.r_[np.zeros(T - 1, bool), True]
            term.append(end if e % 2 == 0 else np.zeros(T, bool))
            tout.append(end if e % 2 == 1 else np.zeros(T, bool))
        f["terminals"] = np.concatenate(term)
        f["timeouts"] = np.concatenate(tout)
        f["rewards"] = np.zeros(int(sum(lengths)))
    return eps


def make_video_folder(root, lengths=(10, 8, 12), seed=5) -> list[dict]:
    """SRC/<episode>/front.mp4 + wrist/000000.png ... + actions.npy|csv + states.npy."""
    from PIL import Image

    root = Path(root)
    eps = make_episodes(lengths, n_views=2, seed=seed)
    for e, ep in enumerate(eps):
        d = root / f"episode_{e}"
        d.mkdir(parents=True)
        write_mp4(d / "front.mp4", ep["frames"][:, 0], fps=15)
        (d / "wrist").mkdir()
        for t, img in enumerate(ep["frames"][:, 1]):
            Image.fromarray(img).save(d / "wrist" / f"{t}.png")  # natural order: 2.png before 10.png
        if e == 1:
            T = len(ep["action"])
            lines = ["timestamp," + ",".join(f"a{i}" for i in range(ep["action"].shape[1]))]
            lines += [f"{t / 15:.4f}," + ",".join(repr(float(x)) for x in row) for t, row in enumerate(ep["action"])]
            (d / "actions.csv").write_text("\n".join(lines) + "\n")
            assert T == len(lines) - 1
        else:
            np.save(d / "actions.npy", ep["action"])
        np.save(d / "states.npy", ep["state"])
    return eps


def make_dp_zarr(path, lengths=(10, 6, 9), keys=("camera_0", "camera_1"), float_img=False, seed=6) -> list[dict]:
    """Diffusion Policy replay buffer: data/<camera> (N, H, W, 3), data/action, data/robot_eef_pose, meta/episode_ends."""
    import zarr

    eps = make_episodes(lengths, n_views=len(keys), seed=seed)
    root = zarr.open_group(str(path), mode="w")
    data = root.create_group("data")
    for v, k in enumerate(keys):
        x = np.concatenate([ep["frames"][:, v] for ep in eps])
        data.array(k, x.astype(np.float32) if float_img else x, chunks=(8, *x.shape[1:]))
    data.array("action", np.concatenate([ep["action"] for ep in eps]))
    data.array("robot_eef_pose", np.concatenate([ep["state"] for ep in eps]))
    data.array("timestamp", np.arange(int(sum(lengths)), dtype=np.float64) / 10)
    root.create_group("meta").array("episode_ends", np.cumsum(lengths).astype(np.int64))
    return eps
