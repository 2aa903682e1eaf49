"""The one rule for outputs (dynamo.outputs, issue 13): a verb writes into a new folder or one it made itself;
--overwrite replaces only the verb's own outputs there; the user's files always stay. (The refusals are cases of
tests/test_bad_input.py; these are the runs that go through.)"""

import json
import shutil

import pytest

from dynamo import DynamoError
from dynamo.cli import main
from dynamo.outputs import MARKER, check_output, claim_output, mark, place_outputs, read_marker


def _tmp_left(folder):
    return [p.name for p in folder.iterdir() if ".tmp" in p.name or ".old" in p.name]


# ---- the rule itself -------------------------------------------------------------------------------------------
def test_new_and_empty_folders_are_claimed_and_marked(tmp_path):
    assert claim_output(tmp_path / "a" / "b", verb="eval") == tmp_path / "a" / "b"
    assert read_marker(tmp_path / "a" / "b") == {"verb": "eval"}
    (tmp_path / "empty").mkdir()
    claim_output(tmp_path / "empty", verb="eval")
    assert read_marker(tmp_path / "empty")["verb"] == "eval"
    # a marked folder holding nothing but its mark counts as empty, for any verb
    assert check_output(tmp_path / "empty", verb="import") == "empty"


def test_place_outputs_replaces_only_the_verbs_own(tmp_path):
    out = tmp_path / "out"
    first = tmp_path / "first"
    first.mkdir()
    (first / "a.txt").write_text("a1")
    (first / "old.png").write_text("stale")
    (first / "sub").mkdir()
    (first / "sub" / "x").write_text("x1")
    place_outputs(first, out, "eval-offline")
    assert not first.exists() and read_marker(out)["outputs"] == ["a.txt", "old.png", "sub"]
    (out / "thesis.txt").write_text("mine")                          # the user's, added later
    second = tmp_path / "second"
    second.mkdir()
    (second / "a.txt").write_text("a2")
    (second / "sub").mkdir()
    (second / "sub" / "y").write_text("y2")
    place_outputs(second, out, "eval-offline")
    assert (out / "thesis.txt").read_text() == "mine"
    assert (out / "a.txt").read_text() == "a2" and not (out / "old.png").exists()   # stale own output removed
    assert sorted(p.name for p in (out / "sub").iterdir()) == ["y"]
    assert read_marker(out)["outputs"] == ["a.txt", "sub"] and not _tmp_left(out) and not _tmp_left(tmp_path)


def test_place_outputs_refuses_a_name_the_user_holds(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    mark(out, "eval-offline", ["report.json"])
    (out / "mse_per_dim.png").write_text("the user's plot")
    new = tmp_path / "new"
    new.mkdir()
    (new / "report.json").write_text("{}")
    (new / "mse_per_dim.png").write_text("ours")
    with pytest.raises(DynamoError, match="mse_per_dim.png"):
        place_outputs(new, out, "eval-offline")
    assert (out / "mse_per_dim.png").read_text() == "the user's plot"


def test_a_mark_cannot_name_paths_outside_its_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "precious").write_text("keep")
    (out / MARKER).write_text(json.dumps({"verb": "eval", "outputs": ["../precious", "/etc/passwd", "ok.mp4"]}))
    (out / "ok.mp4").write_text("v")
    claim_output(out, verb="eval", overwrite=True)
    assert (tmp_path / "precious").read_text() == "keep" and not (out / "ok.mp4").exists()


# ---- the verbs -------------------------------------------------------------------------------------------------
def test_train_policy_overwrite_keeps_the_users_file(toy_store, tmp_path, capsys):
    args = ["train-policy", "--encoder", "state", "--data", str(toy_store.path), "--policy", "knn", "--env", "toy",
            "--out", str(tmp_path / "pol"), "--no-progress"]
    assert main(args) == 0
    assert read_marker(tmp_path / "pol")["verb"] == "train-policy"
    (tmp_path / "pol" / "notes.txt").write_text("my notes")
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err
    assert main(args + ["--overwrite", "--set", "k=3"]) == 0
    assert json.loads((tmp_path / "pol" / "policy.json").read_text())["config"]["k"] == 3
    assert (tmp_path / "pol" / "notes.txt").read_text() == "my notes"
    assert not _tmp_left(tmp_path)
    import dynamo

    assert dynamo.load_policy(tmp_path / "pol").model.config.k == 3


def test_eval_offline_overwrite_replaces_its_report_only(toy_store, tmp_path):
    pol, rep = tmp_path / "pol", tmp_path / "rep"
    assert main(["train-policy", "--encoder", "state", "--data", str(toy_store.path), "--policy", "knn",
                 "--env", "toy", "--out", str(pol), "--no-progress"]) == 0
    ev = ["eval-offline", "--policy", str(pol), "--data", str(toy_store.path), "--out", str(rep), "--no-progress"]
    assert main(ev + ["--holdout", "2"]) == 0
    assert (rep / "episode_006.png").is_file() and (rep / "episode_007.png").is_file()
    (rep / "notes.txt").write_text("my notes")
    assert main(ev + ["--holdout", "1"]) == 2                           # no --overwrite
    assert main(ev + ["--holdout", "1", "--overwrite"]) == 0
    names = sorted(p.name for p in rep.iterdir())
    assert names == [MARKER, "episode_007.png", "mse_per_dim.png", "notes.txt", "report.json"]
    assert json.loads((rep / "report.json").read_text())["episodes"] == [7]
    assert not _tmp_left(tmp_path)


def test_write_train_rerun_with_overwrite(toy_store, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(toy_store.path, data)
    args = ["eval-offline", "--data", str(data), "--holdout", "2", "--write-train", str(tmp_path / "train")]
    assert main(args) == 0 and read_marker(tmp_path / "train")["verb"] == "eval-offline"
    assert main(args) == 2
    assert main(["eval-offline", "--data", str(data), "--holdout", "3", "--write-train", str(tmp_path / "train"),
                 "--overwrite"]) == 0
    from dynamo.data.store import EpisodeStore

    assert EpisodeStore(tmp_path / "train").n_episodes == 5 and EpisodeStore(data).n_episodes == 8


def test_pretrain_overwrite_starts_afresh_and_keeps_the_users_file(toy_store, tmp_path, capsys):
    run = tmp_path / "r"
    args = ["pretrain", "--data", str(toy_store.path), "--preset", "pusht", "--steps", "2", "--arch", "small_cnn",
            "--out", str(run), "--no-progress", "--set", 'arch_kwargs={"embed_dim": 16, "width": 8}',
            "--set", "n_layer=1", "--set", "n_head=2", "--set", "n_embd=8", "--set", "batch_size=8"]
    assert main(args + ["--time-limit", "0"]) == 0                     # stopped after step 1, resumable
    assert read_marker(run)["verb"] == "pretrain"
    (run / "notes.txt").write_text("my notes")
    capsys.readouterr()
    assert main(args) == 2 and "--resume" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0
    assert (run / "notes.txt").read_text() == "my notes" and (run / "encoder.safetensors").is_file()
    log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == sorted({r["step"] for r in log})  # the old run's log went with it


def test_export_overwrite_of_its_own_file(toy_store, tmp_path):
    pol = tmp_path / "pol"
    assert main(["train-policy", "--encoder", "state", "--data", str(toy_store.path), "--policy", "knn",
                 "--env", "toy", "--out", str(pol), "--no-progress"]) == 0
    f = tmp_path / "p.pt"
    assert main(["export", str(pol), "--out", str(f)]) == 0
    assert main(["export", str(pol), "--out", str(f)]) == 2
    assert main(["export", str(pol), "--out", str(f), "--overwrite"]) == 0


def test_eval_report_overwrite_of_its_own_file(tmp_path):
    out = tmp_path / "e.json"
    args = ["eval", "--policy", "random", "--env", "toy", "--episodes", "1", "--max-steps", "2", "--no-progress",
            "--out", str(out)]
    assert main(args) == 0
    assert main(args) == 2
    assert main(args + ["--overwrite"]) == 0 and json.loads(out.read_text())["summary"]["episodes"] == 1


def test_collect_rerun_into_its_own_store_and_an_empty_folder(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    args = ["collect", "toy", "--episodes", "1", "--image-size", "16", "--out", str(tmp_path / "d"), "--no-progress"]
    assert main(args) == 0 and read_marker(tmp_path / "d")["verb"] == "collect"
    capsys.readouterr()
    assert main(args) == 0 and "already complete" in capsys.readouterr().out


def test_a_lock_file_in_the_folder_is_not_a_foreign_file(tmp_path):
    """An output lock inside the folder (this process's, for --out inside --video, or a killed one's) is dynamo's
    bookkeeping, not the user's file; any other file still makes the folder foreign."""
    from dynamo.outputs import check_output

    vid = tmp_path / "vid"
    vid.mkdir()
    (vid / ".eval.json.lock").write_text(json.dumps({"verb": "eval", "pid": 999999}))
    assert check_output(vid, verb="eval", lock=False) == "empty"
    (vid / ".notes.lock").write_text("my own file")
    with pytest.raises(DynamoError, match="holds files dynamo did not write"):
        check_output(vid, verb="eval", lock=False)
