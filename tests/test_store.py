import numpy as np
import pytest
import zarr

from dynamo import DynamoError
from dynamo.data.store import EpisodeStore
from dynamo.data.writer import EpisodeWriter, write_store
from dynamo.data.windows import WindowBatches, split_episodes, window_starts


def _episodes(n=3, views=1, rng=np.random.default_rng(0)):
    return [dict(frames=rng.integers(0, 255, (5 + i, views, 8, 8, 3), dtype=np.uint8),
                 state=rng.normal(size=(5 + i, 4)).astype(np.float32),
                 action=rng.normal(size=(5 + i, 2)).astype(np.float32)) for i in range(n)]


def test_roundtrip_diffusion_policy_layout(tmp_path):
    eps = _episodes(3)
    s = write_store(tmp_path / "d", eps)
    g = zarr.open(str(tmp_path / "d"), mode="r")               # plain zarr, Diffusion Policy's layout
    assert g["data/img"].shape == (18, 8, 8, 3) and g["data/img"].dtype == np.uint8
    assert g["data/action"].dtype == np.float32 and g["data/state"].shape == (18, 4)
    assert g["meta/episode_ends"][:].tolist() == [5, 11, 18] and g["meta/episode_ends"].dtype == np.int64
    assert g.attrs["views"] == ["img"]
    for i, e in enumerate(eps):
        ep = s.episode(i)
        np.testing.assert_array_equal(ep["frames"], e["frames"])
        np.testing.assert_array_equal(ep["action"], e["action"])
    np.testing.assert_array_equal(s.frames_at([0, 17]), np.stack([eps[0]["frames"][0], eps[2]["frames"][-1]]))


def test_multiview_keys_and_foreign_store(tmp_path):
    s = write_store(tmp_path / "mv", _episodes(2, views=2))
    assert s.views == ["img", "img_1"] and s.frames(0, 3).shape == (3, 2, 8, 8, 3)
    # a store written by someone else (no views attribute, Diffusion Policy's own keys)
    g = zarr.open_group(str(tmp_path / "dp"), mode="w")
    g.create_group("data").array("img", np.zeros((6, 4, 4, 3), np.uint8))
    g["data"].array("action", np.zeros((6, 2), np.float32))
    g.create_group("meta").array("episode_ends", np.array([2, 6], np.int64))
    s2 = EpisodeStore(tmp_path / "dp")
    assert s2.views == ["img"] and s2.n_episodes == 2 and s2.episode_lengths.tolist() == [2, 4]


def test_writer_is_atomic_and_resumable(tmp_path):
    eps = _episodes(3)
    w = EpisodeWriter(tmp_path / "out", attrs={"seed": 1})
    w.add_episode(**eps[0])
    assert not (tmp_path / "out").exists()                      # nothing at the output until commit
    del w                                                       # "killed"
    w = EpisodeWriter(tmp_path / "out", attrs={"seed": 1}, resume=True)
    assert w.n_episodes == 1
    for e in eps[1:]:
        w.add_episode(**e)
    s = w.commit()
    ref = write_store(tmp_path / "ref", eps)
    np.testing.assert_array_equal(s.frames(0, s.n_steps), ref.frames(0, ref.n_steps))
    with pytest.raises(DynamoError, match="other settings"):
        w = EpisodeWriter(tmp_path / "other", attrs={"seed": 1})
        w.add_episode(**eps[0])
        EpisodeWriter(tmp_path / "other", attrs={"seed": 2}, resume=True)
    with pytest.raises(DynamoError, match="already exists"):
        EpisodeWriter(tmp_path / "out")
    EpisodeWriter(tmp_path / "early", attrs={"seed": 1})        # killed before its first episode
    w = EpisodeWriter(tmp_path / "early", attrs={"seed": 1}, resume=True)
    assert w.n_episodes == 0
    w.add_episode(**eps[0])
    assert w.commit().n_episodes == 1


def test_bad_inputs(tmp_path):
    with pytest.raises(DynamoError, match="no such dataset"):
        EpisodeStore(tmp_path / "missing")
    (tmp_path / "corrupt").mkdir()
    (tmp_path / "corrupt" / ".zgroup").write_text("{not json")
    with pytest.raises(DynamoError, match=r"corrupt/\.zgroup: not JSON"):     # the file named (issue 23)
        EpisodeStore(tmp_path / "corrupt")
    (tmp_path / "corrupt" / ".zgroup").write_text('{"zarr_format": 2}')
    (tmp_path / "corrupt" / "data").mkdir()
    with pytest.raises(DynamoError, match="no data"):
        EpisodeStore(tmp_path / "corrupt")
    w = EpisodeWriter(tmp_path / "x")
    with pytest.raises(DynamoError, match=r"\(T, V, H, W, 3\) uint8"):
        w.add_episode(frames=np.zeros((4, 8, 8), np.uint8))
    with pytest.raises(DynamoError, match="action has 3 steps"):
        w.add_episode(frames=np.zeros((4, 8, 8, 3), np.uint8), action=np.zeros((3, 2)))


def test_windows_cover_last_frame_and_split_by_episode(tmp_path):
    s = write_store(tmp_path / "d", _episodes(3))            # lengths 5, 6, 7
    starts = window_starts(s, np.arange(3), 5)
    assert starts.tolist() == [0, 5, 6, 11, 12, 13]           # last window of each episode included
    with pytest.raises(DynamoError, match="fewer than obs_context"):
        window_starts(s, np.arange(3), 6)
    tr, va = split_episodes(10, 0.2, seed=3)
    assert len(va) == 2 and not set(tr) & set(va) and sorted([*tr, *va]) == list(range(10))
    assert split_episodes(10, 0.2, seed=3)[1].tolist() == va.tolist()
    wb = WindowBatches(s, np.arange(3), 3, batch_size=4, seed=0)
    b = wb.load(wb.batch(0))
    assert b["frames"].shape == (4, 3, 1, 3, 8, 8) and b["action"].shape == (4, 3, 2)
    # every window stays in one episode
    ends = s.episode_ends
    for st in wb.starts[wb.batch(1)]:
        e = np.searchsorted(ends, st, side="right")
        assert st + 3 <= ends[e]


def test_segments_cover_every_window_once_per_epoch(tmp_path):
    """Segments of L frames tile each episode's windows: one epoch trains on every window exactly once, windows
    past an episode's end are marked invalid, and L = W gives exactly the one-window sampler."""
    from dynamo.data.writer import write_store

    rng = np.random.default_rng(0)
    lens = [9, 4, 15, 6]
    eps = [{"frames": rng.integers(0, 255, (n, 1, 8, 8, 3), dtype=np.uint8), "state": np.zeros((n, 1), np.float32),
            "action": np.arange(n, dtype=np.float32)[:, None]} for n in lens]
    s = write_store(tmp_path / "seg", iter(eps))
    W, L = 3, 6
    wb = WindowBatches(s, np.arange(4), W, batch_size=8, seed=0, segment=L)
    assert wb.segments_per_step == 2                          # 8 windows / 4 per segment
    seen = []
    for step in range(wb.steps_per_epoch):
        b = wb.load(wb.batch(step))
        assert b["frames"].shape == (2, L, 1, 3, 8, 8) and b["valid"].shape == (2, L - W + 1)
        assert b["window_index"].tolist() == np.flatnonzero(b["valid"].numpy().reshape(-1)).tolist()
        for st, ok in zip(wb.starts[wb.batch(step)], b["valid"].numpy()):
            seen += [int(st) + j for j in np.flatnonzero(ok)]
    assert sorted(seen) == window_starts(s, np.arange(4), W).tolist()   # every window once
    one = WindowBatches(s, np.arange(4), W, batch_size=4, seed=0)
    assert one.segment == W and "valid" not in one.load(one.batch(0))
    assert one.starts.tolist() == window_starts(s, np.arange(4), W).tolist()


def test_a_kill_at_any_write_then_resume_gives_the_same_store(tmp_path, monkeypatch):
    """Kill the writer at every one of its file writes (zarr grows an array's shape before it writes the rows, so
    some instants leave half an episode, or an episode_ends entry with no value yet): reopening with resume=True
    and writing the rest gives a store identical, file for file, to an uninterrupted one."""
    from kill_points import kill_anywhere_then_rerun

    eps = _episodes(3)
    eps[1]["frames"] = np.concatenate([eps[1]["frames"]] * 7)       # 42 frames: an episode across image chunks
    for k in ("state", "action"):
        eps[1][k] = np.concatenate([eps[1][k]] * 7)

    def run(out):
        w = EpisodeWriter(out, attrs={"seed": 1}, resume=True)
        for e in eps[w.n_episodes:]:
            w.add_episode(**e, episode_meta={"episode_seeds": len(w.ends) * 10})
        return w.commit()

    for s in kill_anywhere_then_rerun(monkeypatch, tmp_path, run):
        assert s.n_episodes == 3


def test_resume_trusts_only_the_committed_count(tmp_path):
    """An episode_ends entry written after the last commit (its value not yet, or a garbage one) is dropped, and
    the arrays are cut back to the committed rows, not to 0."""
    eps = _episodes(3)
    w = EpisodeWriter(tmp_path / "out", attrs={"seed": 1})
    for e in eps[:2]:
        w.add_episode(**e)
    g = zarr.open_group(str(w.tmp), mode="r+")
    g["meta/episode_ends"].resize(3)                                 # shape grown, the value never written: 0
    g["data/img"].append(eps[2]["frames"][:3, 0])
    w = EpisodeWriter(tmp_path / "out", attrs={"seed": 1}, resume=True)
    assert w.n_episodes == 2 and w.ends == [5, 11]
    assert zarr.open_group(str(w.tmp))["data/img"].shape[0] == 11
    w.add_episode(**eps[2])
    ref = write_store(tmp_path / "ref", eps, attrs={"seed": 1})
    np.testing.assert_array_equal(w.commit().frames(0, 18), ref.frames(0, 18))


def test_attrs_differ_is_the_one_comparison_of_dataset_attrs():
    """dynamo.data.store.attrs_differ: JSON values (a tuple is a list), ``views`` ignored, keys of either side count
    unless only_wanted, and the differences named in ``want``'s order."""
    from dynamo.data.store import attrs_differ

    want = {"env": "toy", "image_size": 32, "names": ("a", "b")}
    assert attrs_differ({"env": "toy", "image_size": 32, "names": ["a", "b"], "views": ["img"]}, want) is None
    assert attrs_differ({"image_size": 64, "env": "pusht", "names": ["a", "b"]}, want) == \
        "env='pusht', not 'toy', image_size=64, not 32"
    assert attrs_differ({**want, "extra": 1}, want) == "extra=1, not None"
    assert attrs_differ({**want, "extra": 1}, want, only_wanted=True) is None
    assert attrs_differ({"env": "toy"}, want, only_wanted=True) == "image_size=None, not 32, names=None, not ['a', 'b']"
