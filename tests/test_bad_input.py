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
import pkgutil
import shutil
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
