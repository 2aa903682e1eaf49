"""dynamo.envs.collect / `dynamo collect`: the store on disk, determinism across workers, resume, bad input."""

import types

import numpy as np
import pytest

pytest.importorskip("gym_pusht")
zarr = pytest.importorskip("zarr")

from dynamo import DynamoError  # noqa: E402
from dynamo.cli import main  # noqa: E402
from dynamo.envs import collect as C  # noqa: E402
from dynamo.envs import pusht  # noqa: E402

SIZE, N, SEED = 24, 2, 3  # candidates 300000, 300001


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "pusht.zarr"
    C.collect("pusht", N, image_size=SIZE, seed=SEED, out=out, workers=1, progress=False)
    return out


def arrays(path):
    root = zarr.open_group(str(path), mode="r")
    return {k: root["data"][k][:] for k in root["data"].array_keys()} | {"ends": root["meta"]["episode_ends"][:]}


def test_store_opens_with_plain_zarr_in_dp_layout(reference):
    root = zarr.open_group(str(reference), mode="r")
    img, state, action = root["data"]["img"], root["data"]["state"], root["data"]["action"]
    ends = root["meta"]["episode_ends"][:]
    assert ends.dtype == np.int64 and len(ends) == N and np.all(np.diff(ends) > 0)
    n = int(ends[-1])
    assert img.shape == (n, SIZE, SIZE, 3) and img.dtype == np.uint8
    assert state.shape == (n, 5) and state.dtype == np.float32
    assert action.shape == (n, 2) and action.dtype == np.float32
    assert dict(root.attrs)["env"] == "pusht" and root.attrs["image_size"] == SIZE and root.attrs["seed"] == SEED
    assert list(root["meta"]["episode_seeds"][:]) == [SEED * C.SEED_STRIDE, SEED * C.SEED_STRIDE + 1]
    # each episode's final stored state is a success: recompute coverage in a fresh simulator
    st = state[:]
    for e in ends:
        assert pusht.state_coverage(st[e - 1]) > pusht.SUCCESS_COVERAGE
    # and each episode starts at its seed's reset state
    starts = np.concatenate([[0], ends[:-1]])
    for s, seed in zip(starts, root["meta"]["episode_seeds"][:]):
        obs, _ = pusht.make_env(image_size=SIZE).reset(seed=int(seed))
        assert np.array_equal(st[s], obs["state"]) and np.array_equal(img[s], obs["pixels"][0])


def test_two_workers_write_the_same_dataset(reference, tmp_path):
    out = tmp_path / "w2.zarr"
    C.collect("pusht", N, image_size=SIZE, seed=SEED, out=out, workers=2, progress=False)
    a, b = arrays(reference), arrays(out)
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_killed_collection_resumes_where_it_stopped(reference, tmp_path):
    out = tmp_path / "resumed.zarr"

    def kill_after_first(n, ep):
        if n == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        C.collect("pusht", N, image_size=SIZE, seed=SEED, out=out, progress=False, on_episode=kill_after_first)
    assert not out.exists() and (tmp_path / "resumed.zarr.partial").exists()
    ran = []
    C.collect("pusht", N, image_size=SIZE, seed=SEED, out=out, progress=False, on_episode=lambda n, ep: ran.append(n))
    assert ran == [2]  # only the missing episode was run
    a, b = arrays(reference), arrays(out)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert not (tmp_path / "resumed.zarr.partial").exists()


def _fake_module(fail_odd=True):
    def expert_episode(seed, image_size):
        T = 3 + seed % 4
        frames = np.full((T, 1, image_size, image_size, 3), seed % 251, np.uint8)
        ok = not (fail_odd and seed % 2)
        return {"frames": frames, "state": np.full((T, 5), seed, np.float32), "action": np.zeros((T, 2), np.float32),
                "success": ok, "metrics": {"success": ok}}

    return types.SimpleNamespace(expert_episode=expert_episode)


def test_failed_episodes_are_skipped_deterministically(tmp_path, monkeypatch):
    monkeypatch.setattr(C, "env_module", lambda name: _fake_module())
    monkeypatch.setattr(C, "_episode", lambda module, seed, size, *_: (seed, _fake_module().expert_episode(seed, size)))
    store = C.collect("toy", 3, image_size=8, seed=0, out=tmp_path / "f.zarr", progress=False)
    assert list(zarr.open_group(str(store.path))["meta"]["episode_seeds"][:]) == [0, 2, 4]
    assert store.n_episodes == 3 and list(store.episode_lengths) == [3, 5, 3]
    with pytest.raises(DynamoError, match="successful episodes"):
        C.collect("toy", 3, image_size=8, seed=0, out=tmp_path / "g.zarr", progress=False, max_candidates=4)
    assert not (tmp_path / "g.zarr").exists() and (tmp_path / "g.zarr.partial").exists()


def test_bad_input_is_refused_and_nothing_is_overwritten(reference, tmp_path, capsys):
    before = arrays(reference)
    with pytest.raises(DynamoError, match="unknown environment"):
        C.collect("nope", 2, out=tmp_path / "x")
    for n in (0, -3):
        with pytest.raises(DynamoError, match="positive"):
            C.collect("pusht", n, out=tmp_path / "x")
    with pytest.raises(DynamoError, match="different dataset"):
        C.collect("pusht", N, image_size=SIZE + 8, seed=SEED, out=reference)
    with pytest.raises(DynamoError, match="different dataset"):
        C.collect("pusht", N, image_size=SIZE, seed=SEED + 1, out=reference)
    # the same dataset again: nothing to do
    assert C.collect("pusht", N, image_size=SIZE, seed=SEED, out=reference, progress=False).n_episodes == N
    # a partial collection with other settings in the same place is refused too
    (tmp_path / "p.zarr.partial").mkdir()
    zarr.open_group(str(tmp_path / "p.zarr.partial"), mode="w").attrs.update({"env": "pusht", "image_size": 64})
    with pytest.raises(DynamoError, match="other settings"):
        C.collect("pusht", 1, image_size=SIZE, out=tmp_path / "p.zarr")
    # a folder that is not a store
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("keep me")
    with pytest.raises(DynamoError, match="not a dataset"):
        C.collect("pusht", 1, out=tmp_path / "notes")
    assert (tmp_path / "notes" / "a.txt").read_text() == "keep me"
    after = arrays(reference)
    assert all(np.array_equal(before[k], after[k]) for k in before)
    # through the CLI: one line on stderr, exit code 2
    capsys.readouterr()
    assert main(["collect", "nope", "--episodes", "2", "--out", str(tmp_path / "y")]) == 2
    assert main(["collect", "pusht", "--episodes", "0", "--out", str(tmp_path / "y")]) == 2
    assert main(["collect", "pusht", "--episodes", "2", "--image-size", "64", "--out", str(reference)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("dynamo collect: error:") for line in err)
    assert not (tmp_path / "y").exists()


def test_cli_collect_json(tmp_path, capsys, monkeypatch):
    import json

    monkeypatch.setattr(C, "env_module", lambda name: _fake_module(fail_odd=False))
    monkeypatch.setattr(C, "_episode", lambda module, seed, size, *_: (seed, _fake_module(False).expert_episode(seed, size)))
    assert main(["collect", "toy", "--episodes", "2", "--image-size", "8", "--out", str(tmp_path / "d"),
                 "--no-progress", "--json"]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["episodes"] == 2 and s["steps"] == 3 + 4


def test_sigkilled_cli_collection_resumes(reference, tmp_path):
    """A `dynamo collect` process killed with SIGKILL mid-run: rerunning the command finishes the same dataset."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed.zarr"
    cmd = [sys.executable, "-m", "dynamo", "collect", "pusht", "--episodes", str(N), "--image-size", str(SIZE),
           "--seed", str(SEED), "--out", str(out), "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ends = tmp_path / "killed.zarr.partial" / "meta" / "episode_ends"
    deadline = time.time() + 120
    try:
        while time.time() < deadline and proc.poll() is None:
            if ends.exists() and len(zarr.open_array(str(ends), mode="r")[:]) >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "collection finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert not out.exists()
    assert subprocess.run(cmd, env=env, capture_output=True).returncode == 0
    a, b = arrays(reference), arrays(out)
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_killed_before_the_first_episode_starts_afresh(tmp_path, monkeypatch):
    monkeypatch.setattr(C, "env_module", lambda name: _fake_module(fail_odd=False))
    monkeypatch.setattr(C, "_episode", lambda module, seed, size, *_: (seed, _fake_module(False).expert_episode(seed, size)))

    def boom(module, seed, size, *_):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(C, "_episode", boom)
        with pytest.raises(KeyboardInterrupt):
            C.collect("toy", 2, image_size=8, out=tmp_path / "d", progress=False)
    assert (tmp_path / "d.partial").exists() and not (tmp_path / "d").exists()
    store = C.collect("toy", 2, image_size=8, out=tmp_path / "d", progress=False)
    assert store.n_episodes == 2


def test_a_kill_at_any_write_then_rerun_gives_the_same_store(tmp_path, monkeypatch):
    """`collect` killed at each of its file writes (issue 13: zarr grows episode_ends' shape before it writes the
    value, and the old resume cut every array to 0 rows): rerunning it gives a store identical, file for file, to
    an uninterrupted collection, seeds included."""
    from kill_points import kill_anywhere_then_rerun

    monkeypatch.setattr(C, "env_module", lambda name: _fake_module())
    monkeypatch.setattr(C, "_episode", lambda module, seed, size, *_: (seed, _fake_module().expert_episode(seed, size)))
    kill_anywhere_then_rerun(monkeypatch, tmp_path, lambda out: C.collect("toy", 3, image_size=8, out=out, progress=False))


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_die_with_a_sigkilled_parent(tmp_path):
    """A parent running `worker_pool(2)` is SIGKILLed while both workers are busy: they are gone within seconds
    (PR_SET_PDEATHSIG), not left to run their episodes to the end."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from kill_points import alive

    tests = str(Path(__file__).parent)
    code = ("import sys, time; from dynamo.utils import worker_pool; import kill_points\n"
            "with worker_pool(2) as pool:\n"
            f"    fs = [pool.submit(kill_points.touch_and_sleep, {str(tmp_path)!r}) for _ in range(2)]\n"
            "    time.sleep(600)\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([tests, os.environ.get("PYTHONPATH", "")])}
    parent = subprocess.Popen([sys.executable, "-c", code], env=env)
    workers = []
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(workers) < 2:
            assert parent.poll() is None, "the parent ended early"
            workers = [int(p.name) for p in tmp_path.iterdir() if p.name.isdigit()]
            time.sleep(0.1)
        assert len(workers) == 2 and all(alive(w) for w in workers)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.time() + 10
        while time.time() < deadline and any(alive(w) for w in workers):
            time.sleep(0.1)
        assert not any(alive(w) for w in workers), "worker processes outlived their SIGKILLed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for w in workers:
            if alive(w):
                os.kill(w, signal.SIGKILL)
