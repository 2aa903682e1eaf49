"""Import throughput per format: frames/s of `import_dataset` on synthetic datasets in each exact schema.

    OMP_NUM_THREADS=1 python benchmarks/import_formats.py [--episodes 12 --length 50 --size 96]

Each figure is the best of three runs (the machine may be shared: compare rows of one run). Every
dataset has the same episodes (2 cameras where the format allows, size x size RGB, 3-d action, 5-d
state); steps/s counts time steps, frames/s every camera's frame (steps x views). Video formats pay for
decoding (h264 via PyAV; LeRobot v3.0 with AV1 as LeRobot writes it), all pay for the store's lz4
compression. The memory line imports the same LeRobot dataset at 1x and 4x the number of episodes in
fresh processes and prints both peak RSS values: streaming means they should be about equal.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fixtures_formats as F  # noqa: E402


def cases(n, T, seed=0):
    lengths = [T] * n
    return [
        ("lerobot v2.1 (h264 mp4)", "lerobot", lambda p: F.make_lerobot_v21(p, lengths), {}),
        ("lerobot v2.1 (png in parquet)", "lerobot", lambda p: F.make_lerobot_v21(p, lengths, image_dtype="image"), {}),
        ("lerobot v3.0 (av1 mp4, packed)", "lerobot",
         lambda p: F.make_lerobot_v30(p, lengths, files=(tuple(range(n // 2)), tuple(range(n // 2, n))), codec="libsvtav1"), {}),
        ("hdf5 robomimic", "hdf5", lambda p: F.make_robomimic(Path(str(p) + ".hdf5"), lengths), {}),
        ("hdf5 d4rl (1 camera)", "hdf5", lambda p: F.make_d4rl(Path(str(p) + ".hdf5"), lengths), {"state_key": "infos/qpos"}),
        ("video folder (mp4 + png)", "video", lambda p: F.make_video_folder(p, lengths), {}),
        ("zarr copy (DP real keys)", "zarr", lambda p: F.make_dp_zarr(p, lengths), {"state_key": "robot_eef_pose"}),
    ]


def peak_rss_mb(src: Path, out: Path) -> float:
    code = ("import resource, sys; from dynamo.data.formats import import_dataset; "
            f"import_dataset('lerobot', {str(src)!r}, {str(out)!r}, progress=False); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--length", type=int, default=50)
    ap.add_argument("--size", type=int, default=96)
    a = ap.parse_args()
    F.H = F.W = a.size
    from dynamo.data.formats import import_dataset

    tmp = Path(tempfile.mkdtemp(prefix="bench_import_"))
    print(f"{a.episodes} episodes x {a.length} steps, {a.size}x{a.size} RGB, CPU threads: OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    print(f"{'format':34s} {'steps':>6s} {'views':>5s} {'seconds':>8s} {'steps/s':>8s} {'frames/s':>9s}")
    for i, (name, fmt, make, kw) in enumerate(cases(a.episodes, a.length)):
        src = tmp / f"src{i}"
        eps = make(src)
        if fmt == "hdf5":
            src = Path(str(src) + ".hdf5")
        dt = float("inf")
        for r in range(3):  # best of three: the first also pays one-time imports; the machine is shared
            t = time.perf_counter()
            store = import_dataset(fmt, src, tmp / f"out{i}_{r}", progress=False, **kw)
            dt = min(dt, time.perf_counter() - t)
        assert store.n_episodes == len(eps)
        n, v = store.n_steps, store.n_views
        print(f"{name:34s} {n:6d} {v:5d} {dt:8.2f} {n / dt:8.0f} {n * v / dt:9.0f}")

    small, big = tmp / "mem_small", tmp / "mem_big"
    F.make_lerobot_v21(small, [a.length] * 4)
    F.make_lerobot_v21(big, [a.length] * 16)
    m1, m4 = peak_rss_mb(small, tmp / "mem_small.out"), peak_rss_mb(big, tmp / "mem_big.out")
    print(f"peak RSS, lerobot v2.1 import: 4 episodes {m1:.0f} MB, 16 episodes {m4:.0f} MB (ratio {m4 / m1:.2f})")
    import shutil

    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
