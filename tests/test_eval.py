"""dynamo.eval.rollout / `dynamo eval`: policies, seeds, metrics, per-episode JSON, videos."""

import functools
import json

import numpy as np
import pytest

pytest.importorskip("gym_pusht")

from dynamo import DynamoError  # noqa: E402
from dynamo.cli import main  # noqa: E402
from dynamo.envs.collect import candidate_seed  # noqa: E402
from dynamo.eval import rollout  # noqa: E402
from dynamo.eval.video import tile_views, upscale, write_video  # noqa: E402

PUSHT_KEYS = {"final_coverage_mean", "max_coverage_mean", "success_rate", "episodes"}


class HoldPolicy:
    """Stays where it is: a policy that only reads the observation (like a learned one)."""

    def __init__(self):
        self.resets = 0

    def reset(self):
        self.resets += 1

    def act(self, obs):
        assert obs["pixels"].shape == (1, 16, 16, 3) and obs["pixels"].dtype == np.uint8
        return obs["state"][:2]


def test_expert_succeeds_and_writes_videos_and_json(tmp_path):
    res = rollout.evaluate("pusht", functools.partial(rollout.ExpertPolicy, "pusht"), 2, workers=1, image_size=32,
                           video_dir=tmp_path / "v", n_videos=1, out=tmp_path / "r.json", progress=False)
    s, eps = res["summary"], res["episodes"]
    assert PUSHT_KEYS <= s.keys() and s["episodes"] == 2
    assert s["success_rate"] == 1.0 and s["final_coverage_mean"] > 0.95
    assert [e["seed"] for e in eps] == [rollout.eval_seed(0, 0), rollout.eval_seed(0, 1)]
    assert all(e["final_coverage"] > 0.95 and e["max_coverage"] >= e["final_coverage"] and e["steps"] < 300 for e in eps)
    assert "video" in eps[0] and "video" not in eps[1]
    import imageio.v2 as imageio

    frames = [f for f in imageio.get_reader(eps[0]["video"])]
    assert len(frames) == eps[0]["steps"] + 1 and frames[0].shape[0] >= 256
    saved = json.loads((tmp_path / "r.json").read_text())
    assert saved["summary"]["episodes"] == 2 and len(saved["episodes"]) == 2


def test_random_policy_in_two_workers_is_seeded_and_poor():
    a = rollout.evaluate("pusht", rollout.RandomPolicy, 2, workers=2, image_size=16, max_steps=40, progress=False)
    b = rollout.evaluate("pusht", rollout.RandomPolicy, 2, workers=1, image_size=16, max_steps=40, progress=False)
    assert a["episodes"][0]["steps"] == 40 and a["summary"]["success_rate"] == 0.0
    for ea, eb in zip(a["episodes"], b["episodes"]):
        assert ea["final_coverage"] == eb["final_coverage"] and ea["max_coverage"] == eb["max_coverage"]


def test_toy_expert_episodes_do_not_depend_on_the_workers():
    """The toy expert's noise is reseeded from each episode's seed (as when demonstrations are made), so its
    evaluation is the same episodes for 1 and 2 workers (it used to carry one noise stream across a worker's
    episodes)."""
    from functools import partial

    one = rollout.evaluate("toy_fixed", partial(rollout.ExpertPolicy, "toy_fixed"), 4, workers=1, image_size=16,
                           progress=False)
    two = rollout.evaluate("toy_fixed", partial(rollout.ExpertPolicy, "toy_fixed"), 4, workers=2, image_size=16,
                           progress=False)
    assert [e["steps"] for e in one["episodes"]] == [e["steps"] for e in two["episodes"]]
    assert [e["final_distance"] for e in one["episodes"]] == [e["final_distance"] for e in two["episodes"]]


def test_any_policy_object_runs_to_the_step_limit():
    res = rollout.evaluate("pusht", HoldPolicy, 2, seed=5, image_size=16, max_steps=7, progress=False)
    assert [e["steps"] for e in res["episodes"]] == [7, 7]
    assert res["episodes"][0]["seed"] == rollout.eval_seed(5, 0)
    # a policy that never moves leaves the block where it started: coverage constant
    assert all(e["final_coverage"] == pytest.approx(e["max_coverage"]) for e in res["episodes"])


def test_eval_seeds_never_overlap_collection_seeds():
    collect_max = candidate_seed(9_999, 99_999)
    assert rollout.eval_seed(0, 0) > collect_max


def test_bad_input():
    with pytest.raises(DynamoError, match="unknown environment"):
        rollout.evaluate("nope", HoldPolicy, 1)
    with pytest.raises(DynamoError, match="positive"):
        rollout.evaluate("pusht", HoldPolicy, 0)


def test_cli_eval_json_last_line(tmp_path, capsys):
    rc = main(["eval", "--policy", "random", "--env", "pusht", "--episodes", "2", "--max-steps", "10",
               "--image-size", "16", "--no-progress", "--json", "--video", str(tmp_path / "vid"), "--n-videos", "1"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert PUSHT_KEYS <= s.keys() and s["episodes"] == 2 and s["policy"] == "random"
    assert (tmp_path / "vid" / "eval.json").exists() and len(s["videos"]) == 1
    assert main(["eval", "--policy", str(tmp_path / "missing"), "--episodes", "1"]) == 2
    assert "not a policy folder" in capsys.readouterr().err


def test_video_tiles_views_side_by_side(tmp_path):
    f = np.zeros((3, 2, 8, 8, 3), np.uint8)
    f[:, 1] = 255
    t = tile_views(f)
    assert t.shape == (3, 8, 16, 3) and t[0, 0, 0, 0] == 0 and t[0, 0, 15, 0] == 255
    assert upscale(t, 64).shape == (3, 64, 128, 3)
    p = write_video(tmp_path / "a.mp4", f)
    assert p.exists() and p.stat().st_size > 0
    g = write_video(tmp_path / "b.gif", f)
    assert g.suffix == ".gif" and g.exists()


def test_cli_eval_a_trained_policy_dir(tmp_path, capsys):
    """POLICY_DIR goes through dynamo.load_policy; the env defaults to the one its training data came from."""
    pytest.importorskip("torch")
    from dynamo.data.writer import write_store

    rng = np.random.default_rng(0)
    eps = [{"frames": rng.integers(0, 255, (20, 1, 16, 16, 3), dtype=np.uint8),
            "state": rng.uniform(50, 450, (20, 5)).astype(np.float32),
            "action": rng.uniform(50, 450, (20, 2)).astype(np.float32)} for _ in range(2)]
    write_store(tmp_path / "data", eps, attrs={"env": "pusht"})
    rc = main(["train-policy", "--encoder", "state", "--data", str(tmp_path / "data"), "--policy", "mlp",
               "--out", str(tmp_path / "pol"), "--steps", "3", "--no-progress"])
    if rc != 0:
        pytest.skip("train-policy is not usable here")
    capsys.readouterr()
    assert main(["eval", "--policy", str(tmp_path / "pol"), "--episodes", "1", "--max-steps", "5",
                 "--image-size", "16", "--no-progress", "--json"]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["env"] == "pusht" and s["steps"] == 5 and PUSHT_KEYS <= s.keys()
    assert main(["eval", "--policy", str(tmp_path / "pol"), "--env", "toy", "--episodes", "1"]) == 2
    assert "cannot be evaluated on 'toy'" in capsys.readouterr().err


class DyingPolicy(HoldPolicy):
    def act(self, obs):
        import os

        os._exit(3)  # a worker killed mid-episode (OOM killer, segfault...)


def test_a_dead_worker_is_a_clear_error():
    with pytest.raises(DynamoError, match="worker process died"):
        rollout.evaluate("pusht", DyingPolicy, 2, workers=2, image_size=16, max_steps=5, progress=False)


def _printed_eval(monkeypatch, capsys, env, summary) -> list[str]:
    """What `dynamo eval` prints (beside its --json line) for an evaluation that returned ``summary``."""
    monkeypatch.setattr(rollout, "policy_factory", lambda spec, env_name, overrides=None: (HoldPolicy, "stub", None, env))
    monkeypatch.setattr(rollout, "evaluate", lambda *a, **k: {"summary": summary, "episodes": []})
    assert main(["eval", "--policy", "stub", "--env", env, "--no-progress", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert json.loads(lines[-1])["per_task"] == summary["per_task"]          # the JSON keeps every task
    return lines[1:-1]


def test_eval_prints_each_goal_and_at_most_ten_tasks(monkeypatch, capsys):
    libero = {"success_rate": 0.5, "episodes": 4, "env_steps_per_s": 10.0,
              "success_per_goal": {"open_the_drawer": 0.5, "turn_on_the_stove": 1.0},
              "per_task": {"open_the_drawer": {"success_rate": 0.5, "episodes": 2},
                           "turn_on_the_stove": {"success_rate": 1.0, "episodes": 2}}}
    assert _printed_eval(monkeypatch, capsys, "libero_goal", libero) == ["  open_the_drawer: 0.50",
                                                                          "  turn_on_the_stove: 1.00"]
    tasks = {f"task {i}": {"tasks_completed_mean": 1.0, "episodes": 1} for i in range(11)}
    kitchen = {"tasks_completed_mean": 1.0, "episodes": 11, "env_steps_per_s": 10.0, "per_task": tasks}
    assert _printed_eval(monkeypatch, capsys, "kitchen", kitchen) == ["  11 tasks: per-task numbers in --out/--json"]
    kitchen["per_task"] = dict(list(tasks.items())[:10])
    printed = _printed_eval(monkeypatch, capsys, "kitchen", kitchen)
    assert printed == [f"  task {i}: tasks_completed_mean 1.000 over 1 episodes" for i in range(10)]
