"""dynamo reproduce: the tables as data, budgets equal in images seen, and a tiny cached, resumable run.

The tiny run is Table 1 on a 6-episode toy store at 32 px: Random and DynaMo (4 pretraining steps of a small CNN),
an MLP policy of 20 steps, 2 evaluation episodes of 20 steps; ImageNet (no file given) and R3M (a path that does
not exist) must come out as "weights missing" rows. A second run must skip every stage (stage log and file times),
and a pretraining run killed right after a checkpoint must resume from that step when the command is run again.
"""

from __future__ import annotations

import csv
import json
import time

import pytest
import torch

from dynamo import DynamoError
from dynamo.experiments import tables as R
from dynamo.experiments.reproduce import reproduce

torch.set_num_threads(1)

TINY = {
    "image_size.toy": 32, "episodes.toy": 6, "pretrain_images": 40, "frames_per_step": 10, "ckpt_every": 2,
    "arch": "small_cnn", "pretrain_overrides": {"arch_kwargs": {"embed_dim": 32, "width": 8}, "n_layer": 1,
                                                "n_head": 2, "n_embd": 32},
    "policy_overrides.mlp": dict(obs_horizon=2, pred_horizon=4, action_horizon=4, hidden_dim=32, depth=2, steps=20,
                                 batch_size=32),
    "eval_episodes.toy": 2, "eval_max_steps": 20,
}


def _run(out, say=lambda *_: None, **kw):
    return reproduce(1, envs=["toy"], seeds=1, out=out, methods=["random", "imagenet", "r3m", "dynamo"],
                     weights={"r3m": str(out / "no-such-file.pt")}, budget_overrides=TINY, progress=False,
                     say=say, **kw)


def _stage_log(out):
    return [json.loads(line) for line in (out / "stages.jsonl").read_text().splitlines()]


def test_tiny_report_cache_and_resume(tmp_path):
    out = tmp_path / "report"
    t0 = time.time()
    lines = []
    res = _run(out, say=lines.append)
    assert res["failed"] == 0
    # the progress line: which stage of how many, and the time left (from the stages finished so far)
    assert lines[0].endswith("stage 1/8: collect 6 toy demos at 32 px | ~0 s left (+8 stage(s) not timed yet)")
    assert "pretrain toy/dynamo seed 0 (4 steps x 2 x 5 x 1 = 40 encoder images)" in "\n".join(lines)
    assert "not timed" not in lines[-1] and "left" in lines[-1]
    for name in ("table.md", "table.csv", "plot.png", "neighbours.png", "results.json", "budgets.json"):
        assert (out / name).is_file(), name
    for png in ("plot.png", "neighbours.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    rows = {r["row"]: r for r in csv.DictReader(open(out / "table.csv"))}
    assert set(rows) == {"random", "imagenet", "r3m", "dynamo"}             # missing weights: kept, not dropped
    assert rows["imagenet"]["status"].startswith("weights missing: give --imagenet")
    assert rows["r3m"]["status"].startswith("weights missing:") and "no-such-file.pt" in rows["r3m"]["status"]
    for r in ("random", "dynamo"):
        assert rows[r]["status"] == "ok" and rows[r]["n_seeds"] == "1"
        assert 0.0 <= float(rows[r]["mean"]) <= 1.0                         # toy success rate
        assert rows[r]["probe_r2_mean"] != ""
    assert rows["dynamo"]["paper"] == ""                                      # toy: the paper has no such column
    md = (out / "table.md").read_text()
    assert "weights missing" in md and "DynaMo" in md and "4x2x5x1=40" in md   # the budget split is documented
    nn = res["neighbour_figure"]
    assert set(nn["neighbours"]) == {"Random", "DynaMo"} and all(len(v) == 20 for v in nn["neighbours"].values())

    first = _stage_log(out)
    print({s["kind"] + "/" + s["group"]: s["seconds"] for s in first}, time.time() - t0)
    assert [s["status"] for s in first] == ["ran"] * len(first)
    assert {s["kind"] for s in first} == {"collect", "pretrain", "probe", "policy", "eval"}
    outputs = {s["output"]: (out / s["output"]).stat().st_mtime_ns for s in first}

    # a rerun skips every stage: nothing re-run, no output rewritten
    res2 = _run(out)
    second = _stage_log(out)[len(first):]
    assert len(second) == len(first) and all(s["status"] == "cached" for s in second)
    assert {s["output"]: (out / s["output"]).stat().st_mtime_ns for s in first} == outputs
    assert res2["records"] == res["records"]
    assert (res2["stages_ran"], res2["stages_cached"]) == (0, len(first))

    assert not (next((out / "runs" / "toy32px-6ep").iterdir()) / "ckpt").exists()   # dropped once finished
    assert time.time() - t0 < 90


def test_killed_pretraining_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    import dynamo.train as train

    out = tmp_path / "report"
    save, load = train.save_checkpoint, train.load_checkpoint

    def killed_after_first_checkpoint(run, step, *a, **kw):
        save(run, step, *a, **kw)
        raise KeyboardInterrupt                       # as if the process were stopped right after step 2's checkpoint

    monkeypatch.setattr(train, "save_checkpoint", killed_after_first_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        reproduce(5, envs=["toy"], out=out, methods=["dynamo"], budget_overrides=TINY, progress=False, say=lambda *_: None)
    assert (out / "table.md").is_file()               # the report of what finished is written on the way out
    resumed = []
    monkeypatch.setattr(train, "save_checkpoint", save)

    def recording_load(*a):
        state = load(*a)
        resumed.append(state["step"])
        return state

    monkeypatch.setattr(train, "load_checkpoint", recording_load)
    res = reproduce(5, envs=["toy"], out=out, methods=["dynamo"], budget_overrides=TINY, progress=False, say=lambda *_: None)
    assert resumed == [2] and res["failed"] == 0
    assert len(res["records"][0]["values"]) == 1


def test_budgets_equal_images_seen():
    b = R.budget("mini")
    seen = {}
    for m in ("dynamo", "byol", "byol_t", "moco", "tcn_sv", "mae", "rpt"):
        cfg, window = R.pretrain_config(R.REPS[m], "pusht", 0, b, n_views=1, action_dim=2)
        split = R.budget_split(cfg, window, 1)
        per = {"byol": 2, "byol_t": 2, "moco": 2, "tcn_sv": 3, "mae": 1}.get(m, window)   # online-encoder images
        assert split["per_sample"] == per and split["batch"] == b["frames_per_step"] // per
        seen[m] = split["images"]
        assert seen[m] == split["steps"] * split["batch"] * per
        assert b["pretrain_images"] <= seen[m] < b["pretrain_images"] + split["batch"] * per
    assert seen["dynamo"] == b["pretrain_images"]
    # frame reuse: each frame of a segment is encoded once, so a step of frames_per_step images holds more windows
    bs = R.budget("mini", {"pretrain_overrides": {"segment_len": 16}})
    cfg, window = R.pretrain_config(R.REPS["dynamo"], "pusht", 0, bs, n_views=1, action_dim=2)
    split = R.budget_split(cfg, window, 1)
    assert cfg.segment_len == 16 and split["segments"] == bs["frames_per_step"] // 16 == 3
    assert cfg.batch_size == 3 * (16 - window + 1) and split["images"] == cfg.steps * 3 * 16 >= bs["pretrain_images"]
    mae, _ = R.pretrain_config(R.REPS["mae"], "pusht", 0, b, 1, 2)
    assert mae.arch == b["mae_arch"] and mae.arch_kwargs["img_size"] == b["image_size"]["pusht"]
    abl, _ = R.pretrain_config(R.REPS["no_cov"], "toy", 0, b, 1, 2)
    assert abl.cov_coef == 0.0
    paper, _ = R.pretrain_config(R.REPS["moco"], "pusht", 0, R.budget("paper"), 1, 2)
    assert paper.steps is None and paper.epochs == 200 and paper.batch_size == 1024


def test_budget_overrides_and_tables():
    b = R.budget("mini", {"image_size.pusht": 96, "policy_overrides.mlp.steps": 7})
    assert b["image_size"]["pusht"] == 96 and b["policy_overrides"]["mlp"]["steps"] == 7
    assert R.MINI_BUDGETS["image_size"]["pusht"] == 64                     # the module's dict is untouched
    with pytest.raises(DynamoError, match="unknown budget setting no_such"):
        R.budget("mini", {"no_such": 1})
    assert R.TABLES[1].paper["dynamo"]["pusht"] == 0.66 and R.TABLES[3].paper["moco"]["diffusion"] == 0.67
    assert R.TABLES[5].paper["no_stopgrad"]["blockpush"] == 5 and R.TABLES[5].relative_to == "dynamo"
    for t in R.TABLES.values():
        assert all(r in R.REPS for r in t.rows)


def test_time_left_scales_with_stage_size(tmp_path):
    from dynamo.experiments.stages import Runner, Stage

    (tmp_path / "stages.jsonl").write_text(json.dumps(
        {"kind": "pretrain", "group": "dynamo", "units": 100, "seconds": 10.0, "status": "ran"}) + "\n")
    r = Runner(tmp_path, timings_from=[])
    big = Stage("pretrain", "x", tmp_path / "a", lambda: None, "dynamo", units=1000)
    other = Stage("pretrain", "y", tmp_path / "b", lambda: None, "byol", units=50)     # same kind, other method
    new = Stage("eval", "z", tmp_path / "c", lambda: None, "toy", units=10)             # no timing of its kind
    assert r.estimate([big, other, new]) == (pytest.approx(105.0), 1)


def test_relative_summary():
    from dynamo.eval.report import summarise

    recs = [{"row": "dynamo", "label": "DynaMo", "column": "toy", "values": [0.5, 0.7]},
            {"row": "no_cov", "label": "No cov", "column": "toy", "values": [0.3, 0.3]}]
    s = {r["row"]: r for r in summarise(recs, relative_to="dynamo")}
    assert s["dynamo"]["relative_mean"] == pytest.approx(100.0)
    assert s["no_cov"]["relative_mean"] == pytest.approx(50.0) and s["no_cov"]["relative_std"] == pytest.approx(0.0)


def test_table4_finetunes_from_the_imagenet_file(tmp_path):
    import torchvision

    path = tmp_path / "resnet18-f37072fd.pth"           # a random ResNet18 in torchvision's release layout
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), path)
    out = tmp_path / "t4"
    res = reproduce(4, envs=["toy"], seeds=1, out=out, methods=["imagenet", "dynamo_ft"],
                    weights={"imagenet": str(path)}, budget_overrides=TINY, progress=False, say=lambda *_: None)
    assert res["failed"] == 0
    rec = {r["row"]: r for r in res["records"]}
    assert set(rec) == {"imagenet", "dynamo_ft"} and all(len(r["values"]) == 1 for r in rec.values())
    ft = json.loads(next((out / "runs" / "toy32px-6ep").glob("dynamo_ft-*/config.json")).read_text())["config"]
    assert ft["init"] == f"imagenet:{path}" and ft["lr"] == 1e-5 and ft["arch"] == "resnet18"
    assert rec["dynamo_ft"]["paper"] is None and R.TABLES[4].paper["dynamo_ft"]["pusht"] == 0.50


def test_table5_runs_in_the_robot_toy_world_by_default(tmp_path):
    """Table 5's default column is toy_robot (the big arm is the agent, as in the paper's robot scenes); the plain toy
    world stays available with --envs toy. A dry run lists the stages without running any."""
    res = reproduce(5, out=tmp_path / "r", dry_run=True, progress=False, say=lambda *_: None)
    text = res["table_text"]
    assert "collect 120 toy_robot demos at 64 px" in text
    assert "pretrain toy_robot/no_inverse seed 0" in text and "pretrain toy_robot/dynamo seed 0" in text
    assert not (tmp_path / "r" / "data").exists()                            # nothing was run
    cfg, _ = R.pretrain_config(R.REPS["dynamo"], "toy_robot", 0, R.budget("mini"), n_views=1, action_dim=2)
    assert cfg.preset == "toy" and cfg.method == "dynamo" and not cfg.dyn_center   # the toy preset: the paper's objective


def test_centred_dynamo_row_differs_from_the_faithful_one_by_its_switch_only():
    b = R.budget("mini")
    faithful, _ = R.pretrain_config(R.REPS["dynamo"], "pusht", 0, b, n_views=1, action_dim=2)
    centred, _ = R.pretrain_config(R.REPS["dynamo_center"], "pusht", 0, b, n_views=1, action_dim=2)
    assert not faithful.dyn_center and centred.dyn_center            # the paper's Push-T preset is faithful
    a, c = faithful.to_dict(), centred.to_dict()
    assert {k for k in a if a[k] != c[k]} == {"dyn_center"}
    assert "dynamo_center" in R.TABLES[1].rows and "dynamo_center" not in R.TABLES[1].paper


def test_shared_pretraining_pretrains_once_and_says_so(tmp_path):
    out = tmp_path / "shared"
    res = reproduce(1, envs=["toy"], seeds=2, out=out, methods=["dynamo", "state"], budget_overrides=TINY,
                    share_pretraining=True, progress=False, say=lambda *_: None)
    assert res["failed"] == 0
    assert len(list((out / "runs" / "toy32px-6ep").iterdir())) == 1          # one pretraining for both seeds
    rec = next(r for r in res["records"] if r["row"] == "dynamo")
    assert len(rec["values"]) == 2 and len(rec["probe_r2"]) == 1             # 2 policy seeds, 1 representation
    assert len(list((out / "policies" / "toy32px-6ep").iterdir())) == 4      # dynamo and state, 2 seeds each
    state = next(r for r in res["records"] if r["row"] == "state")          # the ground-truth-state reference row
    assert len(state["values"]) == 2 and state["probe_r2"] == [] and state["status"] == "ok"
    assert json.loads(next((out / "policies" / "toy32px-6ep").glob("state-*/policy.json")).read_text())["encoder"] == "state"
    assert "Pretraining shared" in (out / "table.md").read_text()


def test_a_failed_stage_marks_its_dependants_and_the_run_goes_on(tmp_path):
    from dynamo.experiments.stages import Runner, Stage

    def boom():
        raise ValueError("no such thing\nsecond line")

    def write(path):
        return lambda: path.write_text("{}")

    lines = []
    r = Runner(tmp_path, say=lines.append)
    bad = r.add(Stage("pretrain", "bad", tmp_path / "a", boom))
    after = r.add(Stage("probe", "after bad", tmp_path / "b", write(tmp_path / "b"), deps=[bad]))
    other = r.add(Stage("probe", "other", tmp_path / "c", write(tmp_path / "c")))
    r.run()
    assert bad.error == "failed: ValueError: no such thing" and after.error == bad.error and not after.finished()
    assert other.ran and other.finished() and r.counts == {"ran": 1, "cached": 0, "failed": 1}
    assert "Traceback" in (tmp_path / "errors.log").read_text() and lines[1] == "[reproduce] bad: failed: ValueError: no such thing"
    r.run()                                   # the finished stage is cached, the failed one is tried again
    assert [s["status"] for s in _stage_log(tmp_path)] == ["failed", "ran", "failed", "cached"]


def test_libero_goal_is_a_column_at_both_scales_with_goal_conditioned_policies():
    assert R.TABLES[1].paper["dynamo"]["libero_goal"] == 0.93 and R.TABLES[1].paper["byol"]["libero_goal"] == 0.28
    assert R.TABLES[5].paper["no_stopgrad"]["libero_goal"] == 0
    for scale, px, eps in (("mini", 64, 100), ("paper", 224, 500)):
        b = R.budget(scale)
        assert b["image_size"]["libero_goal"] == px and b["episodes"]["libero_goal"] == eps
        cfg, window = R.pretrain_config(R.REPS["dynamo"], "libero_goal", 0, b, n_views=2, action_dim=7)
        assert cfg.schedule == "constant" and cfg.z_dim == 32 and cfg.obs_context == 5    # the paper's LIBERO preset
        o = R.policy_overrides(b, b["policy"], "libero_goal", 0, True)
        assert o["goal_conditioned"] is True and o["proprio_dims"] == 16
    assert "goal_conditioned" not in R.policy_overrides(R.budget("mini"), "mlp", "pusht", 0, False)
    assert R.ENV_METRIC["libero_goal"] == "success_rate" and R.PAPER_POLICY_PRESET["libero_goal"] == "libero"
