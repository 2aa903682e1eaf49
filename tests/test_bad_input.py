"""Bad input never loses the user's files, never shows a traceback, never succeeds silently (issue 13).

Each case (tests/bad_input/*.py) runs the `dynamo` command in-process in a working folder holding a tiny toy store,
a tiny pretrained encoder and a tiny policy, plus whatever the case sets up. It asserts:
- the exit status;
- one error line on stderr (argparse's usage line may precede it), naming the field, file or problem;
- no traceback;
- every file that was in the folder before the command is still there with the same bytes (sha256).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import os
import pkgutil
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import bad_input
from dynamo.cli import main


def _cases():
    out = []
    for m in sorted(pkgutil.iter_modules(bad_input.__path__), key=lambda m: m.name):
        out += importlib.import_module(f"bad_input.{m.name}").CASES
    ids = [c.id for c in out]
    assert len(ids) == len(set(ids)), "duplicate case ids"
    return out


CASES = _cases()


def snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def base(tmp_path_factory, toy_store):
    """A tiny store, a tiny encoder run and a tiny kNN policy, made once and copied into each case's folder."""
    from dynamo.encoders import save_encoder
    from dynamo.encoders.resnet import SmallCNNEncoder

    b = tmp_path_factory.mktemp("bad_input_base")
    shutil.copytree(toy_store.path, b / "toy")
    save_encoder(SmallCNNEncoder(embed_dim=8, width=8), b / "run", {"arch": "small_cnn", "arch_kwargs": {"embed_dim": 8, "width": 8}})
    assert main(["train-policy", "--encoder", "state", "--data", str(b / "toy"), "--policy", "knn", "--env", "toy",
                 "--out", str(b / "pol"), "--no-progress"]) == 0
    return b


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, base, tmp_path, capsys):
    w = tmp_path / "w"
    shutil.copytree(base, w)
    if case.setup:
        case.setup(w)
    before = snapshot(w)
    argv = [a.replace("{w}", str(w)) if isinstance(a, str) else str(a) for a in case.argv]
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as e:   # argparse
        code = e.code if isinstance(e.code, int) else 1
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip() and not ln.startswith("usage:") and not ln.startswith(" ")]
    assert code == case.code, f"exit {code}, expected {case.code}; stderr: {err[-800:]}"
    if case.code != 0:
        assert len(lines) >= 1, f"no error message; stdout: {out[-400:]}"
        msg = lines[-1]
        assert "error" in msg.lower(), msg
        if case.says:
            assert case.says.lower() in msg.lower(), msg
    after = snapshot(w)
    changed = [k for k, h in before.items() if after.get(k) != h]
    assert not changed, f"the user's files changed or went missing: {changed[:10]}"
    if case.after:
        case.after(w)


# ---- issue 23: one writer per output (two processes), a full disk, a SIGKILLed run's temporaries ------------------
# runs `dynamo ARGS` with MODULE.FUNCTION held until the file GATE exists (at most 300 s): a run that a second
# process meets live, however slowly that one starts (the test processes may run at nice 19)
SLOW = """
import importlib, os, sys, time
mod, fn, gate = sys.argv[1], sys.argv[2], sys.argv[3]
m = importlib.import_module(mod)
orig = getattr(m, fn)
def held(*a, **k):
    t = time.time()
    while not os.path.exists(gate) and time.time() - t < 300:
        time.sleep(0.05)
    return orig(*a, **k)
setattr(m, fn, held)
from dynamo.cli import main
sys.exit(main(sys.argv[4:]))
"""


def _env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).parent)}


def _held(w, target, gate, argv):
    mod, fn = target.rsplit(".", 1)
    return subprocess.Popen([sys.executable, "-c", SLOW, mod, fn, str(gate), *argv], cwd=w, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _dynamo(w, argv, timeout=300):
    return subprocess.run([sys.executable, "-m", "dynamo", *argv], cwd=w, env=_env(), capture_output=True, text=True,
                          timeout=timeout)


def _wait_for_lock(w, name, proc, timeout=300):
    """Until ``proc`` holds the lock of ``w/name`` (its lock file names its pid)."""
    from dynamo.outputs import lock_path

    t = time.time()
    while time.time() - t < timeout:
        assert proc.poll() is None, proc.communicate()
        try:
            if json.loads(lock_path(w / name).read_text())["pid"] == proc.pid:
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.1)
    raise AssertionError(f"{name}: the first process never took the lock")


def _one_error_line(r, says):
    err = r.stderr
    assert "Traceback" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, err)
    assert "error" in lines[0] and says in lines[0], lines[0]


TP2 = ["train-policy", "--encoder", "state", "--data", "toy", "--policy", "knn", "--env", "toy", "--no-progress"]
COLLECT = ["collect", "toy", "--episodes", "6", "--image-size", "16", "--out", "d", "--no-progress"]


def test_two_collects_on_one_out_the_second_is_refused_and_the_first_store_stays_whole(base, tmp_path):
    """Item 1: a second `collect` of a live --out names the first process and never touches its partial store."""
    from dynamo.data.store import EpisodeStore

    w = tmp_path / "w"
    shutil.copytree(base, w)
    gate = tmp_path / "go"
    first = _held(w, "dynamo.envs.collect._episode", gate, COLLECT)
    _wait_for_lock(w, "d", first)
    second = _dynamo(w, COLLECT)
    _one_error_line(second, f"pid {first.pid}")
    gate.touch()
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0 and "wrote 6 episodes" in out, err
    store = EpisodeStore(w / "d")
    assert store.n_episodes == 6 and (w / "d" / ".zgroup").is_file()
    again = _dynamo(w, COLLECT)                       # the first is done: a rerun finds its store complete
    assert again.returncode == 0 and "already complete" in again.stdout, again.stderr
    assert not [p.name for p in w.iterdir() if p.name.startswith(".") or p.name.endswith(".partial")]


def test_two_exports_on_one_out_the_second_is_refused(base, tmp_path):
    """The smaller one: two concurrent `export` runs on one --out; the second waits for nobody and replaces nothing."""
    w = tmp_path / "w"
    shutil.copytree(base, w)
    argv = ["export", "pol", "--out", "m.pt"]
    gate = tmp_path / "go"
    first = _held(w, "dynamo.policies.export.build_module", gate, argv)
    _wait_for_lock(w, "m.pt", first)
    second = _dynamo(w, argv + ["--overwrite"])
    _one_error_line(second, f"pid {first.pid}")
    gate.touch()
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert json.loads((w / "m.pt.json").read_text())["format"] == "torchscript"
    assert not [p.name for p in w.iterdir() if p.name.startswith(".")]


def test_train_policy_second_writer_refused_and_a_killed_runs_temporaries_are_cleaned(base, tmp_path):
    """The smaller ones: a concurrent `train-policy` on one --out is refused (even with --overwrite); a SIGKILLed
    one leaves .OUT.tmpPID/ and its lock file, which the next run removes."""
    w = tmp_path / "w"
    shutil.copytree(base, w)
    argv = TP2 + ["--out", "P"]
    first = _held(w, "dynamo.policies.train.fit", tmp_path / "never", argv)
    _wait_for_lock(w, "P", first)
    t = time.time()
    while not list(w.glob(".P.tmp*")) and time.time() - t < 300:
        time.sleep(0.1)
    _one_error_line(_dynamo(w, argv + ["--overwrite"]), f"pid {first.pid}")
    first.send_signal(signal.SIGKILL)
    first.communicate(timeout=30)
    assert [p.name for p in w.glob(".P.tmp*")] == [f".P.tmp{first.pid}"]       # what a SIGKILL leaves
    r = _dynamo(w, argv)
    assert r.returncode == 0, r.stderr
    assert (w / "P" / "policy.json").is_file()
    assert not [p.name for p in w.iterdir() if p.name.startswith(".")]          # no temporary, no lock file


@pytest.fixture
def full_disk(tmp_path):
    """A 96 KiB tmpfs at tmp_path/full, filled by ``fill(free_kib)``; skipped where mounting is not allowed."""
    d = tmp_path / "full"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")

    def fill(free_kib):
        f = d / "filler"
        f.unlink(missing_ok=True)
        with open(f, "wb") as fh:
            fh.write(b"\0" * ((96 - free_kib) * 1024))
        return d
    try:
        yield fill
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def _temporaries(root: Path):
    return [str(p.relative_to(root)) for p in root.rglob("*")
            if any(t in p.name for t in (".tmp", ".partial", ".lock", ".old"))]


@pytest.mark.parametrize("verb,free", [("train-policy", 0), ("export", 8), ("pretrain", 40), ("eval", 0)])
def test_a_full_disk_is_one_line_and_leaves_no_temporary(verb, free, base, full_disk, tmp_path, capsys):
    """Item 4: ENOSPC (a real full tmpfs) is one line naming the file or --out, exit 2, nothing temporary left."""
    d = full_disk(free)
    w = tmp_path / "w"
    shutil.copytree(base, w)
    b = str(w)
    argv = {"train-policy": ["train-policy", "--encoder", "state", "--data", f"{b}/toy", "--policy", "knn", "--env",
                             "toy", "--no-progress", "--out", f"{d}/pol"],
            "export": ["export", f"{b}/pol", "--out", f"{d}/m.pt"],
            "pretrain": ["pretrain", "--data", f"{b}/toy", "--preset", "toy", "--steps", "1", "--arch", "small_cnn",
                         "--batch-size", "4", "--no-progress", "--out", f"{d}/run"],
            "eval": ["eval", "--policy", f"{b}/pol", "--env", "toy", "--episodes", "1", "--max-steps", "2",
                     "--no-progress", "--out", f"{d}/e.json"]}[verb]
    before = snapshot(w)
    capsys.readouterr()
    code = main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    assert "no space left on device" in lines[0] and str(d) in lines[0], lines[0]
    assert not _temporaries(d), _temporaries(d)
    after = snapshot(w)
    assert all(after.get(k) == h for k, h in before.items())


def test_quickstart_rerun_with_other_settings_makes_new_stages(tmp_path, capsys):
    """Item 3: a stage's cache key holds what decides it; a rerun with another --seed / --steps trains and probes
    anew (the old run stays, as it was), and the report describes the new one."""
    q = tmp_path / "q"
    args = ["quickstart", "--out", str(q), "--episodes", "4", "--image-size", "16", "--steps", "1", "--no-policy"]
    assert main(args) == 0
    first = json.loads((q / "report.json").read_text())["settings"]
    old = snapshot(q / "runs")
    capsys.readouterr()
    assert main(args[:-3] + ["--steps", "2", "--seed", "1", "--no-policy"]) == 0
    out = capsys.readouterr().out
    assert "already trained" not in out and "pretraining DynaMo" in out
    second = json.loads((q / "report.json").read_text())["settings"]
    assert (second["steps"], second["seed"]) == (2, 1) and second["run"] != first["run"] and second["data"] != first["data"]
    assert json.loads((Path(second["run"]) / "encoder.json").read_text())["step"] == 2
    assert json.loads((Path(first["run"]) / "encoder.json").read_text())["step"] == 1
    assert all(snapshot(q / "runs").get(k) == h for k, h in old.items())


def test_a_failed_collect_leaves_no_partial_and_one_with_no_episode_is_replaced(base, tmp_path):
    """Item 5: a partial store with no committed episode (another image size, the run killed) does not block the
    corrected command: it is replaced, not refused as "made with other settings"."""
    from dynamo.cli import main as dynamo
    from dynamo.data.store import EpisodeStore
    from dynamo.data.writer import EpisodeWriter
    from dynamo.envs.collect import dataset_attrs

    w = tmp_path / "w"
    w.mkdir()
    EpisodeWriter(w / "d", attrs=dataset_attrs("toy", 5000, 0))   # as a killed run leaves it: the skeleton only
    from dynamo.outputs import release_locks

    release_locks()
    assert (w / "d.partial" / ".zgroup").is_file()
    assert dynamo(["collect", "toy", "--episodes", "2", "--image-size", "16", "--out", str(w / "d"), "--no-progress"]) == 0
    assert EpisodeStore(w / "d").n_episodes == 2 and not (w / "d.partial").exists()


@pytest.mark.skipif(not (importlib.util.find_spec("mujoco") and importlib.util.find_spec("gymnasium_robotics")),
                    reason="needs the kitchen extra")
@pytest.mark.parametrize("backend", ["osmesa", "glfw"])
def test_kitchen_with_a_gl_backend_that_cannot_render_here_is_one_line(backend, tmp_path):
    """Item 5: MUJOCO_GL=osmesa / glfw where they cannot make a context is one line naming MUJOCO_GL (or works)."""
    env = {**_env(), "MUJOCO_GL": backend}
    for k in ("DISPLAY", "PYOPENGL_PLATFORM"):          # as a user's shell has them (no display, no platform)
        env.pop(k, None)
    r = subprocess.run([sys.executable, "-m", "dynamo", "eval", "--policy", "random", "--env", "kitchen", "--episodes",
                        "1", "--max-steps", "1", "--image-size", "16", "--no-progress"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
    if r.returncode != 0:
        _one_error_line(r, f"MUJOCO_GL={backend}")


def test_python_api_validates_its_arguments(base, tmp_path):
    """Item 8: `load_policy(P).act(...)` and the exported runner refuse a state with NaN / inf or of the wrong
    length, name the argument; a grey (H, W) image is one view; a corrupt policy JSON names the file and field."""
    import numpy as np

    from dynamo.errors import DynamoError
    from dynamo.policies.deploy import load_policy
    from dynamo.policies.export import export_policy, load_exported

    w = tmp_path / "w"
    shutil.copytree(base, w)
    pol = load_policy(w / "pol")                                 # a kNN policy on the 8-dim toy state
    export_policy(w / "pol", "torchscript", w / "m.pt")
    runner = load_exported(w / "m.pt")
    for p in (pol, runner):
        assert np.isfinite(p.act({"state": np.zeros(8)})).all()
        for bad, says in ((np.full(8, np.nan), "nan or inf"), ([0, 0, np.inf, 0, 0, 0, 0, 0], "nan or inf"),
                          (np.zeros(3), "3 dims"), (np.zeros((2, 8)), "one vector"), ("eight", "numbers")):
            p.reset()
            with pytest.raises(DynamoError, match="(?i)state") as e:
                p.act({"state": bad}) if p is pol else p.act(state=bad)
            assert says in str(e.value).lower(), e.value
    assert main(["train-policy", "--encoder", str(w / "run"), "--data", str(w / "toy"), "--policy", "knn", "--env",
                 "toy", "--out", str(w / "pi"), "--no-progress"]) == 0
    img = load_policy(w / "pi")
    assert np.isfinite(img.act(np.zeros((32, 32), np.uint8))).all()         # (H, W) grey: one view, not 32
    with pytest.raises(DynamoError, match="images"):
        img.act(np.zeros(32, np.uint8))
    meta = json.loads((w / "pol" / "policy.json").read_text())
    for text, says in ((json.dumps(meta)[:60], "corrupt json"), ("\udcff", "corrupt json"),
                       (json.dumps({**meta, "proprio_dims": "x"}), "proprio_dims"),
                       (json.dumps({**meta, "image_size": 5}), "image_size"),
                       (json.dumps({k: v for k, v in meta.items() if k != "policy"}), "policy.json")):
        (w / "pol" / "policy.json").write_bytes(text.encode(errors="surrogateescape"))
        with pytest.raises(DynamoError) as e:
            load_policy(w / "pol")
        assert says in str(e.value).lower(), e.value
    side = json.loads((w / "m.pt.json").read_text())
    for text, says in (("{", "not json"), (json.dumps({**side, "inputs": "state"}), "inputs"),
                       (json.dumps({k: v for k, v in side.items() if k != "obs_horizon"}), "obs_horizon")):
        (w / "m.pt.json").write_text(text)
        with pytest.raises(DynamoError) as e:
            load_exported(w / "m.pt")
        assert says in str(e.value).lower() and "m.pt.json" in str(e.value), e.value
