"""The ``lerobot`` importer: LeRobotDataset folders, format v2.0 / v2.1 and v3.0, read with pyarrow + PyAV.

Both versions describe themselves in ``meta/info.json``: ``codebase_version``, ``fps``, ``chunks_size``,
``features`` ({key: {dtype, shape, names}}, cameras have dtype ``video`` or ``image``), and two path
templates, ``data_path`` and ``video_path``.

v2.x -- one parquet file and one mp4 per camera for each episode::

    meta/info.json       data_path  = data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet
                         video_path = videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4
    meta/episodes.jsonl  one {"episode_index", "tasks", "length"} per line   (episode_chunk = index // chunks_size)

v3.0 -- many episodes per parquet file and per mp4; per-episode offsets in ``meta/episodes``::

    meta/info.json       data_path  = data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet
                         video_path = videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4
    meta/episodes/chunk-000/file-000.parquet   one row per episode: episode_index, length,
                         data/chunk_index, data/file_index, dataset_from_index, dataset_to_index,
                         videos/<key>/chunk_index, videos/<key>/file_index,
                         videos/<key>/from_timestamp, videos/<key>/to_timestamp

Rows of a data file hold ``episode_index``, ``frame_index``, ``timestamp`` (seconds from the episode's
start), ``index``, ``task_index`` and the features (``action``, ``observation.state``, ...; an ``image``
feature is a struct {bytes, path} of an encoded PNG/JPEG). The frame of a ``video`` camera for a row is
the one at ``timestamp`` (v2) or ``from_timestamp + timestamp`` (v3) in its mp4; we take the nearest
decoded frame and reject any farther than half a frame period.

Tasks: an episode's task is the first string of its ``tasks`` (meta/episodes), else the task of its first row's
``task_index`` in ``meta/tasks.jsonl`` (v2) / ``meta/tasks.parquet`` (v3); the LeRobot task string is both the
store's task name and its instruction.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError
from dynamo.data.images import resize_frame, to_uint8_rgb
from dynamo.data.formats._common import (
    Episode, as_rows, concat_rows, decode_image_bytes, read_image_file, split_keys,
)
from dynamo.data.formats.video import read_video_at

CAMERA_DTYPES = ("video", "image")


def _pa():
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    return pa, pc, pq


def column_rows(col, where: str) -> np.ndarray:
    """A parquet column of scalars or (nested) fixed-length lists -> (T, d) float32."""
    pa, _, _ = _pa()
    arr = col.combine_chunks() if hasattr(col, "combine_chunks") else col
    n = len(arr)
    vals = arr
    while pa.types.is_list(vals.type) or pa.types.is_large_list(vals.type) or pa.types.is_fixed_size_list(vals.type):
        vals = vals.flatten()
    try:
        x = vals.to_numpy(zero_copy_only=False)
    except Exception as e:
        raise DynamoError(f"{where}: not a numeric column ({arr.type}: {e})") from None
    if n and x.size % n:
        raise DynamoError(f"{where}: rows have different lengths ({x.size} values for {n} rows)")
    return as_rows(x.reshape(n, -1) if n else x.reshape(0, 0), where)



def read_jsonl(path) -> list:
    """The JSON objects of a JSON-lines file (blank lines skipped); a bad line is one DynamoError naming it."""
    rows = []
    for i, line in enumerate(path.read_text().splitlines()):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise DynamoError(f"{path}: line {i + 1} is not JSON ({e})") from None
    return rows

class LeRobotSource:
    format = "lerobot"

    def __init__(self, src, cameras=None, action_key=None, state_key=None, image_size=None, fps=None):
        self.size, self.target_fps = image_size, fps
        self.root = Path(src)
        info_path = self.root / "meta" / "info.json"
        if not info_path.exists():
            raise DynamoError(f"{info_path}: missing (a LeRobot dataset has meta/info.json)")
        try:
            self.info = json.loads(info_path.read_text())
        except json.JSONDecodeError as e:
            raise DynamoError(f"{info_path}: not valid JSON ({e})") from None
        self.info_path = info_path
        self._check_info()
        version = str(self.info.get("codebase_version", "v2.1"))
        major = version.lstrip("v").split(".")[0]
        self.major = int(major) if major.isdigit() else -1
        if self.major not in (2, 3):
            raise DynamoError(f"{info_path}: codebase_version {version!r} is not supported (v2.0, v2.1, v3.0)")
        self.version = version
        self.fps = float(self.info["fps"])
        self.features = self.info["features"]
        self.chunks_size = int(self.info.get("chunks_size", 1000))

        all_cams = [k for k, f in self.features.items() if f.get("dtype") in CAMERA_DTYPES]
        want = split_keys(cameras)
        if want is None:  # default: every RGB camera (depth maps only when named with --cameras)
            self.cameras = [k for k in all_cams if not (self.features[k].get("info") or {}).get("video.is_depth_map")]
            if not self.cameras:
                raise DynamoError(f"{info_path}: features has no camera (no feature of dtype video or image)")
        else:
            self.cameras = [self._camera_key(c, all_cams) for c in want]
        if any(self.features[c]["dtype"] == "video" for c in self.cameras) and "video_path" not in self.info:
            raise DynamoError(f"{info_path}: no 'video_path' field, but cameras are stored as video")

        self.action_keys = self._keys(action_key, "action", "--action-key")
        self.state_keys = self._keys(state_key, "observation.state", "--state-key")
        self.episodes = self._episode_table()
        self.n_episodes = len(self.episodes)
        self.attrs = {"fps": self.fps, "codebase_version": self.version}
        self.task_table = self._task_table()   # task_index -> task string (meta/tasks.jsonl or tasks.parquet)
        self._cache = (None, None)  # (path, table) of the v3 data file being read

    # ---- metadata -------------------------------------------------------------------------------
    def _check_info(self) -> None:
        """Refuse, with one line naming the field, an info.json whose fields have the wrong type or value."""
        info, where = self.info, self.info_path
        if not isinstance(info, dict):
            raise DynamoError(f"{where}: not a JSON object (got a {type(info).__name__})")
        for k in ("features", "fps", "data_path"):
            if k not in info:
                raise DynamoError(f"{where}: no {k!r} field")
        feats = info["features"]
        if not isinstance(feats, dict) or not feats:
            raise DynamoError(f"{where}: 'features' must be an object {{key: {{dtype, shape, names}}}}")
        for k, f in feats.items():
            if not isinstance(f, dict) or not isinstance(f.get("dtype", ""), str):
                raise DynamoError(f"{where}: features[{k!r}] must be an object with a 'dtype' string, got {f!r}")
        fps = info["fps"]
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not np.isfinite(fps) or fps <= 0:
            raise DynamoError(f"{where}: 'fps' must be a positive number, got {fps!r}")
        cs = info.get("chunks_size", 1000)
        if isinstance(cs, bool) or not isinstance(cs, int) or cs <= 0:
            raise DynamoError(f"{where}: 'chunks_size' must be a positive integer, got {cs!r}")
        for k in ("data_path", "video_path"):
            if info.get(k) is not None and not isinstance(info[k], str):
                raise DynamoError(f"{where}: {k!r} must be a path template string, got {info[k]!r}")
        if not isinstance(info.get("codebase_version", "v2.1"), str):
            raise DynamoError(f"{where}: 'codebase_version' must be a string such as 'v2.1'")

    def _check_rows(self, rows: list, where, need: list[str]) -> list[dict]:
        """The episode table's rows, each an object with integer ``episode_index`` (and ``length``, the keys in
        ``need``: chunk and file indices) and a number for every ``*_timestamp`` key; one line names a bad one."""
        out = []
        for i, r in enumerate(rows):
            if not isinstance(r, dict):
                raise DynamoError(f"{where}: row {i} is not an object ({r!r})")
            r = dict(r)
            times = [k for k in need if k.endswith("_timestamp")]
            ints = ["episode_index", *(k for k in need if k not in times)]
            ints += ["length"] if r.get("length") is not None else []
            for k in ints + times:
                v = r.get(k)
                number = not isinstance(v, bool) and isinstance(v, (int, float)) and np.isfinite(v) and v >= 0
                if not number or (k in ints and v != int(v)):
                    what = "a whole number" if k in ints else "a number"
                    raise DynamoError(f"{where}: row {i}: {k!r} is {v!r}, not {what} >= 0")
                r[k] = int(v) if k in ints else float(v)
            out.append(r)
        return sorted(out, key=lambda r: r["episode_index"])

    def _camera_key(self, c: str, all_cams: list[str]) -> str:
        if c in all_cams:
            return c
        short = [k for k in all_cams if k.split(".")[-1] == c]
        if len(short) == 1:
            return short[0]
        raise DynamoError(f"{self.info_path}: features has no camera {c!r} (cameras: {all_cams})")

    def _keys(self, given, default: str, flag: str) -> list[str]:
        keys = split_keys(given)
        if keys is None:
            return [default] if default in self.features else []
        for k in keys:
            if k not in self.features:
                raise DynamoError(f"{self.info_path}: features has no {k!r} ({flag}; features: {list(self.features)})")
        return keys

    def _episode_table(self) -> list[dict]:
        if self.major == 2:
            path = self.root / "meta" / "episodes.jsonl"
            if path.exists():
                return self._check_rows(read_jsonl(path), path, [])
            n = self.info.get("total_episodes")
            if n is None:
                raise DynamoError(f"{path}: missing, and {self.info_path} has no 'total_episodes'")
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise DynamoError(f"{self.info_path}: 'total_episodes' must be a whole number, got {n!r}")
            return [{"episode_index": i} for i in range(n)]
        _, _, pq = _pa()
        files = sorted((self.root / "meta" / "episodes").glob("**/*.parquet"))
        if not files:
            raise DynamoError(f"{self.root / 'meta' / 'episodes'}: no parquet files (v3.0 keeps per-episode offsets there)")
        rows = []
        for f in files:
            try:
                schema = pq.read_schema(f)
                cols = [c for c in schema.names if not c.startswith("stats/")]
                rows += pq.read_table(f, columns=cols).to_pylist()
            except Exception as e:
                raise DynamoError(f"{f}: unreadable parquet ({type(e).__name__}: {e})") from None
        need = ["episode_index", "data/chunk_index", "data/file_index"]
        for c in self.cameras:
            if self.features[c]["dtype"] == "video":
                need += [f"videos/{c}/chunk_index", f"videos/{c}/file_index", f"videos/{c}/from_timestamp"]
        for k in need:
            if rows and k not in rows[0]:
                raise DynamoError(f"{files[0]}: no column {k!r}")
        return self._check_rows(rows, files[0], need[1:])

    def _task_table(self) -> dict[int, str]:
        """{task_index: task} from meta/tasks.jsonl (v2: {"task_index", "task"} per line) or meta/tasks.parquet (v3:
        a task_index column beside the task strings, pandas' index); {} when neither is there."""
        jl, pqf = self.root / "meta" / "tasks.jsonl", self.root / "meta" / "tasks.parquet"
        rows = []
        if jl.exists():
            rows = read_jsonl(jl)
            where = jl
        elif pqf.exists():
            _, _, pq = _pa()
            try:
                t = pq.read_table(pqf)
            except Exception as e:
                raise DynamoError(f"{pqf}: unreadable parquet ({type(e).__name__}: {e})") from None
            cols = t.column_names
            text = [c for c in ("task", "__index_level_0__") if c in cols] or [
                c for c in cols if c != "task_index" and str(t.schema.field(c).type) in ("string", "large_string")]
            if "task_index" not in cols or not text:
                raise DynamoError(f"{pqf}: expected a task_index column and a column of task strings, got {cols}")
            rows = [{"task_index": r["task_index"], "task": r[text[0]]}
                    for r in t.select(["task_index", text[0]]).to_pylist()]
            where = pqf
        out = {}
        for i, r in enumerate(rows):
            k, task = (r.get("task_index"), r.get("task")) if isinstance(r, dict) else (None, None)
            if isinstance(k, bool) or not isinstance(k, int) or not isinstance(task, str):
                raise DynamoError(f"{where}: row {i}: expected an integer 'task_index' and a 'task' string, got {r!r}")
            out[k] = task
        return out

    def _task(self, ep: dict, table) -> str | None:
        """The episode's task: the first of meta/episodes' ``tasks``, else its first row's ``task_index`` looked up."""
        tasks = ep.get("tasks")
        if isinstance(tasks, str) and tasks:
            return tasks
        if isinstance(tasks, (list, tuple)) and tasks and isinstance(tasks[0], str):
            return tasks[0]
        if "task_index" in table.column_names and len(table) and self.task_table:
            k = int(table["task_index"][0].as_py())
            if k not in self.task_table:
                raise DynamoError(f"{self.root / 'meta'}: episode {int(ep['episode_index'])} has task_index {k}, "
                                  f"which the task table lacks (known: {sorted(self.task_table)})")
            return self.task_table[k]
        return None

    def _path(self, template_key: str, **kw) -> Path:
        template = self.info[template_key]
        try:
            return self.root / template.format(**kw)
        except (KeyError, IndexError, ValueError) as e:
            raise DynamoError(f"{self.info_path}: {template_key} {template!r} is not a template of "
                              f"{{{', '.join(kw)}}} ({type(e).__name__}: {e})") from None

    # ---- one episode ----------------------------------------------------------------------------
    def _rows(self, ep: dict):
        """(path, table) of this episode's rows, in frame order."""
        pa, pc, pq = _pa()
        e = int(ep["episode_index"])
        if self.major == 2:
            path = self._path("data_path", episode_chunk=e // self.chunks_size, episode_index=e,
                              chunk_index=e // self.chunks_size, file_index=e)
            table = self._read_parquet(path)
        else:
            path = self._path("data_path", chunk_index=int(ep["data/chunk_index"]), file_index=int(ep["data/file_index"]),
                              episode_chunk=int(ep["data/chunk_index"]), episode_index=e)
            if self._cache[0] != path:
                self._cache = (path, None)  # drop the previous file before reading the next
                self._cache = (path, self._read_parquet(path))
            table = self._cache[1]
        if "episode_index" in table.column_names:
            table = table.filter(pc.equal(table["episode_index"], e))
        if "frame_index" in table.column_names and len(table):
            order = np.argsort(table["frame_index"].to_numpy(), kind="stable")
            if np.any(np.diff(order) != 1):
                table = table.take(pa.array(order))
        if len(table) == 0:
            raise DynamoError(f"{path}: no rows for episode {e}")
        if "length" in ep and ep["length"] is not None and int(ep["length"]) != len(table):
            raise DynamoError(f"{path}: episode {e} has {len(table)} rows, meta/episodes says length {ep['length']}")
        if self.target_fps is not None:  # the row nearest each t0 + k / fps
            from dynamo.data.formats.video import nearest

            ts = table["timestamp"].to_numpy().astype(np.float64) if "timestamp" in table.column_names \
                else np.arange(len(table)) / self.fps
            targets = ts[0] + np.arange(int(np.floor((ts[-1] - ts[0]) * self.target_fps + 1e-6)) + 1) / self.target_fps
            table = table.take(pa.array(np.unique(nearest(ts, targets))))
        return path, table

    def _read_parquet(self, path: Path):
        _, _, pq = _pa()
        if not path.exists():
            raise DynamoError(f"{path}: missing data file")
        try:
            names = pq.read_schema(path).names
        except Exception as e:
            raise DynamoError(f"{path}: unreadable parquet ({type(e).__name__}: {e})") from None
        want = ["episode_index", "frame_index", "timestamp", "task_index", *self.action_keys, *self.state_keys,
                *[c for c in self.cameras if self.features[c]["dtype"] == "image"]]
        for k in want:
            if k not in names and k not in ("episode_index", "frame_index", "timestamp", "task_index"):
                raise DynamoError(f"{path}: no column {k!r} (columns: {names})")
        try:
            return pq.read_table(path, columns=[k for k in dict.fromkeys(want) if k in names])
        except Exception as e:
            raise DynamoError(f"{path}: unreadable parquet ({type(e).__name__}: {e})") from None

    def _camera(self, cam: str, ep: dict, path: Path, table) -> np.ndarray:
        e = int(ep["episode_index"])
        if self.features[cam]["dtype"] == "image":
            where = f"{path}: column {cam!r}"
            out = []
            for i, v in enumerate(table[cam].to_pylist()):
                if isinstance(v, dict):
                    if v.get("bytes"):
                        out.append(resize_frame(decode_image_bytes(v["bytes"], f"{where} row {i}"), self.size))
                        continue
                    p = v.get("path")
                    if p and (self.root / p).exists():
                        out.append(resize_frame(read_image_file(self.root / p, f"{where} row {i}"), self.size))
                        continue
                    raise DynamoError(f"{where} row {i}: image has neither bytes nor a readable path ({p!r})")
                if v is None:
                    raise DynamoError(f"{where} row {i}: empty image")
                out.append(resize_frame(to_uint8_rgb(np.asarray(v)[None], where)[0], self.size))
            return np.stack(out)
        if "timestamp" in table.column_names:
            ts = table["timestamp"].to_numpy().astype(np.float64)
        else:
            ts = np.arange(len(table)) / self.fps
        if self.major == 2:
            chunk = e // self.chunks_size
            video = self._path("video_path", episode_chunk=chunk, video_key=cam, episode_index=e,
                               chunk_index=chunk, file_index=e)
        else:
            video = self._path("video_path", video_key=cam, chunk_index=int(ep[f"videos/{cam}/chunk_index"]),
                               file_index=int(ep[f"videos/{cam}/file_index"]), episode_index=e, episode_chunk=0)
            ts = ts + float(ep[f"videos/{cam}/from_timestamp"])
        if not video.exists():
            raise DynamoError(f"{video}: missing video for camera {cam!r}, episode {e}")
        return read_video_at(video, ts, tolerance_s=0.5 / self.fps, size=self.size)

    def __iter__(self):
        for ep in self.episodes:
            path, table = self._rows(ep)
            views = [self._camera(c, ep, path, table) for c in self.cameras]
            action = concat_rows([column_rows(table[k], f"{path}: column {k!r}") for k in self.action_keys])
            state = concat_rows([column_rows(table[k], f"{path}: column {k!r}") for k in self.state_keys])
            task = self._task(ep, table)
            yield Episode(name=f"{path} (episode {int(ep['episode_index'])})", views=views, action=action, state=state,
                          task=task, instruction=task)
        self._cache = (None, None)
