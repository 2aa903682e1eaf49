"""Outputs: a verb writes only into a new folder or one it made itself; --out inside an input is refused."""

import json
import shutil

from bad_input import Case


def _keep(w):
    (w / "keep").mkdir()
    (w / "keep" / "thesis.txt").write_text("thesis")


def _file(name, text="the user's own file"):
    def setup(w):
        (w / name).write_text(text)
    return setup


def _marked(name, verb, files=("a.txt",), outputs=None):
    """A folder that dynamo VERB made (its mark), holding ``files``."""
    def setup(w):
        d = w / name
        d.mkdir()
        m = {"verb": verb} if outputs is None else {"verb": verb, "outputs": list(outputs)}
        (d / ".dynamo-output.json").write_text(json.dumps(m))
        for f in files:
            (d / f).write_text(f)
    return setup


def _users_config(w):
    (w / "myrun").mkdir()
    (w / "myrun" / "config.json").write_text('{"my": "experiment settings"}')


def _store_copy(name, mark=None, extra=()):
    """A copy of the toy store (the user's unless ``mark`` names the verb that made it), plus ``extra`` files."""
    def setup(w):
        shutil.copytree(w / "toy", w / name)
        if mark:
            own = sorted(p.name for p in (w / name).iterdir())
            (w / name / ".dynamo-output.json").write_text(json.dumps({"verb": mark, "outputs": own}))
        for f in extra:
            (w / name / f).write_text(f)
    return setup


def _not_made(name):
    def after(w):
        assert not (w / name).exists(), f"{name} was made"
    return after


TP = ["train-policy", "--encoder", "state", "--data", "{w}/toy", "--policy", "knn", "--env", "toy", "--no-progress"]
EO = ["eval-offline", "--policy", "{w}/pol", "--data", "{w}/toy", "--no-progress", "--no-plots"]
PT = ["pretrain", "--data", "{w}/toy", "--preset", "toy", "--steps", "1", "--arch", "small_cnn", "--no-progress"]
EV = ["eval", "--policy", "random", "--env", "toy", "--episodes", "1", "--max-steps", "2", "--no-progress"]

CASES = [
    Case("train-policy-out-is-a-users-folder",
         ["train-policy", "--encoder", "state", "--data", "{w}/toy", "--policy", "knn", "--env", "toy", "--out", "{w}/keep",
          "--no-progress"], setup=_keep, says="keep"),
    Case("train-policy-out-is-the-dataset",
         ["train-policy", "--encoder", "state", "--data", "{w}/toy", "--policy", "knn", "--env", "toy", "--out", "{w}/toy",
          "--no-progress"], says="toy"),
    # train-policy (issue 13, reproduction 1)
    Case("train-policy-out-is-a-users-folder-even-with-overwrite", TP + ["--out", "{w}/keep", "--overwrite"],
         setup=_keep, says="dynamo did not write"),
    Case("train-policy-out-is-a-copy-of-the-dataset-it-trains-on",
         ["train-policy", "--encoder", "state", "--data", "{w}/t2", "--policy", "knn", "--env", "toy", "--out", "{w}/t2",
          "--no-progress", "--overwrite"], setup=_store_copy("t2"), says="input"),
    Case("train-policy-out-inside-the-dataset", TP + ["--out", "{w}/toy/policy"], says="inside",
         after=_not_made("toy/policy")),
    Case("train-policy-out-contains-the-dataset", TP + ["--out", "{w}", "--overwrite"], says="contains"),
    Case("train-policy-out-is-the-encoder-run",
         ["train-policy", "--encoder", "{w}/run", "--data", "{w}/toy", "--policy", "knn", "--env", "toy",
          "--out", "{w}/run", "--no-progress"], says="input"),
    Case("train-policy-out-is-an-existing-file", TP + ["--out", "{w}/notes.txt", "--overwrite"],
         setup=_file("notes.txt"), says="existing file"),
    Case("train-policy-rerun-without-overwrite", TP + ["--out", "{w}/pol"], says="pass --overwrite"),
    Case("train-policy-out-made-by-another-verb", TP + ["--out", "{w}/rep", "--overwrite"],
         setup=_marked("rep", "eval-offline"), says="written by dynamo eval-offline"),
    # eval-offline (reproduction 2)
    Case("eval-offline-out-is-an-existing-file", EO + ["--out", "{w}/report.txt", "--overwrite"],
         setup=_file("report.txt"), says="existing file"),
    Case("eval-offline-out-is-a-users-folder", EO + ["--out", "{w}/keep", "--overwrite"], setup=_keep,
         says="dynamo did not write"),
    Case("eval-offline-out-is-the-policy", EO + ["--out", "{w}/pol", "--overwrite"], says="input"),
    Case("eval-offline-out-inside-the-data", EO + ["--out", "{w}/toy/report"], says="inside",
         after=_not_made("toy/report")),
    Case("eval-offline-write-train-is-the-data",
         ["eval-offline", "--data", "{w}/toy", "--holdout", "2", "--write-train", "{w}/toy", "--overwrite"],
         says="--write-train"),
    Case("eval-offline-write-train-inside-the-data",
         ["eval-offline", "--data", "{w}/toy", "--holdout", "2", "--write-train", "{w}/toy/train"], says="inside",
         after=_not_made("toy/train")),
    Case("eval-offline-write-train-onto-a-users-store",
         ["eval-offline", "--data", "{w}/toy", "--holdout", "2", "--write-train", "{w}/mine", "--overwrite"],
         setup=_store_copy("mine"), says="dynamo did not write"),
    Case("eval-offline-write-train-own-store-holding-a-users-file",
         ["eval-offline", "--data", "{w}/toy", "--holdout", "2", "--write-train", "{w}/tr", "--overwrite"],
         setup=_store_copy("tr", mark="eval-offline", extra=["thesis.txt"]), says="thesis.txt"),
    Case("eval-offline-rerun-without-overwrite", EO + ["--out", "{w}/rep"],
         setup=_marked("rep", "eval-offline", ["report.json"], ["report.json"]), says="pass --overwrite"),
    # pretrain (reproduction 6; --resume with no checkpoint)
    Case("pretrain-out-holds-a-users-config", PT + ["--out", "{w}/myrun"], setup=_users_config, says="myrun"),
    Case("pretrain-out-holds-a-users-config-even-with-overwrite", PT + ["--out", "{w}/myrun", "--overwrite"],
         setup=_users_config, says="dynamo did not write"),
    Case("pretrain-resume-with-no-checkpoint", PT + ["--out", "{w}/fresh", "--resume"], says="no checkpoint",
         after=_not_made("fresh")),
    Case("pretrain-resume-in-a-users-folder", PT + ["--out", "{w}/myrun", "--resume"], setup=_users_config,
         says="no checkpoint"),
    Case("pretrain-resume-own-run-with-no-checkpoint", PT + ["--out", "{w}/r", "--resume"],
         setup=_marked("r", "pretrain", ["config.json"]), says="--overwrite"),
    Case("pretrain-rerun-without-overwrite-or-resume", PT + ["--out", "{w}/r"],
         setup=_marked("r", "pretrain", ["config.json"]), says="pass --overwrite"),
    Case("pretrain-resume-and-overwrite", PT + ["--out", "{w}/r", "--resume", "--overwrite"], says="not both",
         after=_not_made("r")),
    Case("pretrain-out-is-the-dataset", PT + ["--out", "{w}/toy", "--overwrite"], says="input"),
    Case("pretrain-out-inside-the-dataset", PT + ["--out", "{w}/toy/run"], says="inside", after=_not_made("toy/run")),
    Case("pretrain-out-is-an-existing-file", PT + ["--out", "{w}/notes.txt"], setup=_file("notes.txt"),
         says="existing file"),
    # import
    Case("import-out-is-the-source", ["import", "zarr", "{w}/toy", "--out", "{w}/toy", "--overwrite", "--no-progress"],
         says="input"),
    Case("import-out-inside-the-source", ["import", "zarr", "{w}/toy", "--out", "{w}/toy/copy", "--no-progress"],
         says="inside", after=_not_made("toy/copy")),
    Case("import-overwrite-a-users-store", ["import", "zarr", "{w}/toy", "--out", "{w}/mine", "--overwrite",
                                            "--no-progress"], setup=_store_copy("mine"), says="dynamo did not write"),
    Case("import-overwrite-own-store-holding-a-users-file",
         ["import", "zarr", "{w}/toy", "--out", "{w}/d", "--overwrite", "--no-progress"],
         setup=_store_copy("d", mark="import", extra=["thesis.txt"]), says="thesis.txt"),
    Case("import-out-made-by-collect", ["import", "zarr", "{w}/toy", "--out", "{w}/d", "--overwrite", "--no-progress"],
         setup=_store_copy("d", mark="collect"), says="written by dynamo collect"),
    Case("import-out-is-an-existing-file", ["import", "zarr", "{w}/toy", "--out", "{w}/notes.txt", "--overwrite",
                                            "--no-progress"], setup=_file("notes.txt"), says="existing file"),
    # collect
    Case("collect-out-is-an-existing-file", ["collect", "toy", "--episodes", "1", "--image-size", "16",
                                             "--out", "{w}/notes.txt", "--no-progress"], setup=_file("notes.txt"),
         says="existing file"),
    Case("collect-out-is-a-users-folder", ["collect", "toy", "--episodes", "1", "--image-size", "16",
                                           "--out", "{w}/keep", "--no-progress"], setup=_keep, says="keep"),
    Case("collect-out-made-by-another-verb", ["collect", "toy", "--episodes", "1", "--image-size", "16",
                                              "--out", "{w}/rep", "--no-progress"],
         setup=_marked("rep", "eval"), says="written by dynamo eval"),
    # eval
    Case("eval-video-is-a-users-folder", EV + ["--video", "{w}/keep", "--overwrite"], setup=_keep,
         says="dynamo did not write"),
    Case("eval-video-inside-the-policy", ["eval", "--policy", "{w}/pol", "--episodes", "1", "--max-steps", "2",
                                          "--video", "{w}/pol/videos", "--no-progress"], says="inside",
         after=_not_made("pol/videos")),
    Case("eval-out-replaces-a-users-file", EV + ["--out", "{w}/notes.json", "--overwrite"],
         setup=_file("notes.json", '{"mine": 1}'), says="not written by dynamo eval"),
    Case("eval-out-exists-without-overwrite", EV + ["--out", "{w}/e.json"],
         setup=_file("e.json", '{"summary": {}, "episodes": []}'), says="pass --overwrite"),
    Case("eval-out-is-a-folder", EV + ["--out", "{w}/keep"], setup=_keep, says="existing folder"),
    Case("eval-video-rerun-without-overwrite", EV + ["--video", "{w}/vid"],
         setup=_marked("vid", "eval", ["eval.json"], ["eval.json"]), says="pass --overwrite"),
    # export
    Case("export-out-replaces-a-users-file", ["export", "{w}/pol", "--out", "{w}/model.pt", "--overwrite"],
         setup=_file("model.pt"), says="not written by dynamo export"),
    Case("export-out-exists-without-overwrite", ["export", "{w}/pol", "--out", "{w}/model.pt"],
         setup=_file("model.pt"), says="pass --overwrite"),
    Case("export-sidecar-is-a-users-file", ["export", "{w}/pol", "--out", "{w}/model.pt", "--overwrite"],
         setup=_file("model.pt.json"), says="not written by dynamo export"),
    Case("export-out-inside-the-policy", ["export", "{w}/pol", "--out", "{w}/pol/model.pt"], says="inside",
         after=_not_made("pol/model.pt")),
    # reproduce, quickstart
    Case("reproduce-out-is-a-users-folder", ["reproduce", "--table", "5", "--envs", "toy", "--out", "{w}/keep",
                                             "--dry-run"], setup=_keep, says="dynamo did not write"),
    Case("reproduce-out-is-an-existing-file", ["reproduce", "--table", "5", "--envs", "toy", "--out", "{w}/notes.txt",
                                               "--dry-run"], setup=_file("notes.txt"), says="existing file"),
    Case("reproduce-out-made-by-quickstart", ["reproduce", "--table", "5", "--envs", "toy", "--out", "{w}/q",
                                              "--dry-run"], setup=_marked("q", "quickstart"),
         says="written by dynamo quickstart"),
    Case("quickstart-out-is-a-users-folder", ["quickstart", "--out", "{w}/keep"], setup=_keep,
         says="dynamo did not write"),
    Case("quickstart-out-is-an-existing-file", ["quickstart", "--out", "{w}/notes.txt"], setup=_file("notes.txt"),
         says="existing file"),
]
