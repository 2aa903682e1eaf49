"""Simulated kills at every write of a zarr store: the crash-safety tests of the store and of `dynamo collect`.

zarr's DirectoryStore writes each file through a temporary file and ``os.replace``, and removes chunks with
``__delitem__``: those calls are the instants at which a SIGKILL can leave the store. ``kill_at(k)`` makes the
k-th of them (0-based) raise ``Killed`` instead, after leaving behind the temporary file that a write cut off
mid-file would leave; ``count_writes`` counts them for an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import uuid
from pathlib import Path


class Killed(BaseException):
    """Stands for SIGKILL: not an Exception, so nothing on the way catches it."""


@contextlib.contextmanager
def _patched(monkeypatch, on_write):
    from zarr.storage import DirectoryStore

    real_set, real_del = DirectoryStore.__setitem__, DirectoryStore.__delitem__

    def setitem(self, key, value):
        on_write(self, key)
        real_set(self, key, value)

    def delitem(self, key):
        on_write(self, None)
        real_del(self, key)

    with monkeypatch.context() as m:
        m.setattr(DirectoryStore, "__setitem__", setitem)
        m.setattr(DirectoryStore, "__delitem__", delitem)
        yield


@contextlib.contextmanager
def count_writes(monkeypatch, counter: list):
    def on_write(store, key):
        counter.append(key)

    with _patched(monkeypatch, on_write):
        yield


@contextlib.contextmanager
def kill_at(monkeypatch, k: int):
    seen = []

    def on_write(store, key):
        if len(seen) == k:
            if key is not None:   # a write cut off mid-file leaves its temporary file
                path = Path(store.path) / key
                path.parent.mkdir(parents=True, exist_ok=True)
                (path.parent / f"{path.name}.{uuid.uuid4().hex}.partial").write_bytes(b"cut off")
            raise Killed(k)
        seen.append(key)

    with _patched(monkeypatch, on_write):
        yield


def files(root) -> dict:
    """relative path -> sha256 of every file under ``root``."""
    root = Path(root)
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def no_leftovers(out) -> bool:
    out = Path(out)
    return not out.with_name(out.name + ".partial").exists() and not any(
        p.name.startswith(f".{out.name}.old") for p in out.parent.iterdir()) and os.path.isdir(out)


def touch_and_sleep(folder: str, seconds: float = 60.0) -> None:
    """A worker task: mark ``folder/<pid>`` (it runs) and sleep: stands for a long expert episode."""
    import time

    (Path(folder) / str(os.getpid())).write_text("")
    time.sleep(seconds)


def alive(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status and "\nState:\tX" not in status


def kill_anywhere_then_rerun(monkeypatch, tmp_path, run) -> list:
    """For every write of an uninterrupted ``run(tmp_path / "ref")``: kill ``run(out)`` at that write, rerun it, and
    assert the rerun's folder equals the reference file for file with no leftovers. Returns the reruns' results."""
    import pytest

    writes = []
    with count_writes(monkeypatch, writes):
        ref = run(tmp_path / "ref")
    want = files(ref.path)
    assert len(writes) > 20
    results = []
    for k in range(len(writes)):
        out = tmp_path / f"k{k}"
        with pytest.raises(Killed):
            with kill_at(monkeypatch, k):
                run(out)
        results.append(run(out))                                   # the rerun
        assert files(out) == want, f"killed at write {k} ({writes[k]})"
        assert no_leftovers(out)
    return results
