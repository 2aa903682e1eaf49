"""Round two (issue 23): the newer verbs. A dry run writes nothing, the quickstart refuses worlds it cannot run,
a tampered checkpoint is a "corrupt checkpoint", plain user errors name their flag, and names of 246-250
characters work (the temporaries beside them stay within the 255-byte limit).

The two-process cases (one writer per output), the full disk and a SIGKILLed run's temporaries are tests of their
own in tests/test_bad_input.py: they need other processes or a mount.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import tempfile
from pathlib import Path

from bad_input import Case

TP = ["train-policy", "--encoder", "state", "--data", "{w}/toy", "--policy", "knn", "--env", "toy", "--no-progress"]
# an unfinished pretraining run (stopped at step 1 of 2 by the time limit): the one to resume
PT = ["pretrain", "--data", "{w}/toy", "--preset", "toy", "--steps", "2", "--arch", "small_cnn", "--batch-size", "4",
      "--no-progress", "--out", "{w}/ck"]
_CACHE: dict = {}


def _checkpointed_run(w: Path) -> Path:
    """``w/ck``: a pretraining run with one checkpoint (made once per session, then copied, its data path moved)."""
    from dynamo.cli import main

    if "ck" not in _CACHE:
        tmp = Path(tempfile.mkdtemp(prefix="dynamo-ck-"))
        argv = [a.replace("{w}", str(w)).replace(str(w / "ck"), str(tmp / "ck")) for a in PT]
        assert main(argv + ["--time-limit", "0.001"]) == 0
        assert (tmp / "ck" / "ckpt" / "LATEST").is_file()
        _CACHE["ck"] = tmp / "ck"
    ck = w / "ck"
    shutil.copytree(_CACHE["ck"], ck)
    cfg = json.loads((ck / "config.json").read_text())
    cfg["data"] = str(w / "toy")
    (ck / "config.json").write_text(json.dumps(cfg, indent=2))
    return ck


def _tamper_state(fn):
    def setup(w):
        ck = _checkpointed_run(w)
        p = next((ck / "ckpt").glob("step-*")) / "state.json"
        st = json.loads(p.read_text())
        fn(st)
        p.write_text(json.dumps(st))
    return setup


def _tamper_rng(make):
    def setup(w):
        ck = _checkpointed_run(w)
        p = next((ck / "ckpt").glob("step-*")) / "rng.safetensors"
        make(p)
    return setup


def _rng_garbage(p):
    p.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{not json")


def _rng_other_key(p):
    import torch
    from safetensors.torch import save_file

    save_file({"numpy": torch.zeros(4)}, str(p))


def _rng_wrong_dtype(p):
    import torch
    from safetensors.torch import save_file

    save_file({"torch": torch.zeros(3, 3)}, str(p))


def _finished_report(w):
    """A finished Table 5 report (its files as `dynamo reproduce` leaves them)."""
    r = w / "R"
    r.mkdir()
    (r / ".dynamo-output.json").write_text(json.dumps({"verb": "reproduce"}))
    (r / "settings.json").write_text(json.dumps({"table": 5, "envs": ["toy"]}))
    (r / "budgets.json").write_text(json.dumps({"toy": {}}))
    (r / "table.md").write_text("| Table 5 | toy |\n")
    (r / "results.json").write_text(json.dumps({"table": 5}))
    (r / "stages.jsonl").write_text(json.dumps({"kind": "collect", "group": "", "name": "collect toy", "output": "x",
                                                "units": 8, "status": "ran", "seconds": 3.0}) + "\n")


def _files_as_before(name):
    def after(w):
        names = sorted(p.name for p in (w / name).iterdir())
        assert names == [".dynamo-output.json", "budgets.json", "results.json", "settings.json", "stages.jsonl",
                         "table.md"], names
        assert json.loads((w / name / "settings.json").read_text())["table"] == 5
    return after


def _other_log(w):
    (w / "events.jsonl").write_text('{"step": 1, "loss": 0.5}\n{"step": 2, "loss": 0.4}\n')


def _absent(name):
    def after(w):
        assert not (w / name).exists(), f"{name} was made"
        left = [q.name for q in w.iterdir() if q.name.startswith(".") or q.name.endswith(".partial")]
        assert not left, f"a lock, temporary or partial store was left: {left}"
    return after


def _long(n, ext=""):
    return "A" * (n - len(ext)) + ext


def _made(name, *inside):
    def after(w):
        p = w / name
        assert p.exists(), f"{name[:20]}... was not written"
        for f in inside:
            assert (p / f).exists(), f
        long_names = [q.name for q in w.iterdir() if len(q.name.encode()) > 255]
        assert not long_names
        leftovers = [q.name for q in w.iterdir() if q.name.startswith(".") or q.name.endswith(".partial")]
        assert not leftovers, leftovers   # no lock, temporary or partial left beside it
    return after


CASES = [
    # item 2: a dry run writes nothing, even over a finished report of another table
    Case("reproduce-dry-run-over-a-finished-report-writes-nothing",
         ["reproduce", "--table", "1", "--envs", "toy", "--out", "{w}/R", "--dry-run"], setup=_finished_report, code=0,
         after=_files_as_before("R")),
    Case("reproduce-dry-run-of-a-new-report-makes-no-folder",
         ["reproduce", "--table", "5", "--envs", "toy", "--out", "{w}/new", "--dry-run"], code=0,
         after=_absent("new")),
    # item 10: plain user errors
    Case("reproduce-timings-from-a-missing-path", ["reproduce", "--table", "5", "--envs", "toy", "--out", "{w}/R2",
                                                   "--dry-run", "--timings-from", "{w}/nowhere"],
         says="--timings-from"),
    Case("reproduce-timings-from-a-log-of-another-kind",
         ["reproduce", "--table", "5", "--envs", "toy", "--out", "{w}/R2", "--dry-run", "--timings-from",
          "{w}/events.jsonl"], setup=_other_log, says="--timings-from"),
    Case("quickstart-world-it-cannot-run", ["quickstart", "--out", "{w}/q", "--world", "kitchen"], says="--world",
         after=_absent("q")),
    Case("quickstart-unknown-world", ["quickstart", "--out", "{w}/q", "--world", "nowhere"], says="--world"),
    Case("train-policy-encoder-random-seed-not-a-number",
         ["train-policy", "--encoder", "random:abc", "--data", "{w}/toy", "--policy", "knn", "--env", "toy",
          "--out", "{w}/p", "--no-progress"], says="random:SEED"),
    # item 9: more proprioception dims than the state has, refused at training time
    Case("train-policy-proprio-beyond-the-state", TP + ["--out", "{w}/p", "--proprio", "100"], says="--proprio",
         after=_absent("p")),
    # item 6: a tampered checkpoint
    Case("pretrain-resume-state-without-step", PT + ["--resume"], setup=_tamper_state(lambda s: s.pop("step")),
         says="corrupt checkpoint"),
    Case("pretrain-resume-negative-step", PT + ["--resume"], setup=_tamper_state(lambda s: s.update(step=-50)),
         says="corrupt checkpoint"),
    Case("pretrain-resume-step-past-the-total", PT + ["--resume"],
         setup=_tamper_state(lambda s: s.update(step=10**9)), says="corrupt checkpoint"),
    Case("pretrain-resume-step-not-a-number", PT + ["--resume"], setup=_tamper_state(lambda s: s.update(step="1")),
         says="corrupt checkpoint"),
    Case("pretrain-resume-state-without-optimiser", PT + ["--resume"], setup=_tamper_state(lambda s: s.pop("optim")),
         says="corrupt checkpoint"),
    Case("pretrain-resume-rng-not-safetensors", PT + ["--resume"], setup=_tamper_rng(_rng_garbage),
         says="corrupt checkpoint"),
    Case("pretrain-resume-rng-without-torch-state", PT + ["--resume"], setup=_tamper_rng(_rng_other_key),
         says="corrupt checkpoint"),
    Case("pretrain-resume-rng-of-the-wrong-shape", PT + ["--resume"], setup=_tamper_rng(_rng_wrong_dtype),
         says="corrupt checkpoint"),
    # smaller ones: legal names of 246-250 characters work, their temporaries and locks stay within the limit
    Case("train-policy-out-of-250-characters", TP + ["--out", "{w}/" + _long(250)], code=0,
         after=_made(_long(250), "policy.json")),
    Case("collect-out-of-250-characters", ["collect", "toy", "--episodes", "1", "--image-size", "16",
                                           "--out", "{w}/" + _long(250), "--no-progress"], code=0,
         after=_made(_long(250), ".zgroup")),
    Case("export-out-of-248-characters", ["export", "{w}/pol", "--out", "{w}/" + _long(246, ".pt")], code=0,
         after=_made(_long(246, ".pt"))),
]

# item 5: the kitchen at a size the renderer will not make (refused before any model or GL; no partial store left)
if importlib.util.find_spec("mujoco") and importlib.util.find_spec("gymnasium_robotics"):
    CASES += [
        Case("eval-kitchen-at-an-image-size-too-large-to-render",
             ["eval", "--policy", "random", "--env", "kitchen", "--episodes", "1", "--max-steps", "1", "--image-size",
              "5000", "--no-progress"], says="--image-size"),
        Case("collect-kitchen-at-an-image-size-too-large-to-render",
             ["collect", "kitchen", "--episodes", "1", "--image-size", "5000", "--out", "{w}/k", "--no-progress"],
             says="--image-size", after=_absent("k")),
    ]
