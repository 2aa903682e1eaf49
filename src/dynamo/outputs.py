"""The one rule for outputs: nothing of the user's is ever lost.

- A verb writes only into a new folder, or into one that it made itself. A folder a verb makes is marked with
  ``.dynamo-output.json`` (the verb's name and, where known, the names of the entries it wrote).
- An existing empty folder (nothing in it, or only the mark) is claimed like a new one.
- A folder the verb made needs ``--overwrite`` (or ``--resume`` where the verb has it), and even then only the
  verb's own outputs are replaced: the entries its mark lists and the ones it writes now. Any other file in it stays.
- An existing file, a folder that is not empty and has no mark, or one another verb made, is refused, even with
  ``--overwrite``.
- An output equal to, inside, or containing one of the verb's inputs (datasets, runs, policies) is refused.

Every refusal is a one-line :class:`dynamo.DynamoError` naming the path.

    claim_output(out, verb=...)        check, make and mark a folder the verb then writes in place
    check_output(out, verb=...)        check only (the folder is made at the end by place_outputs / mark)
    place_outputs(tmp, out, verb)      move a finished folder's entries into ``out``, replacing only the verb's own
    check_file_output(out, verb=...)   the same rule for a verb whose output is one file

One writer at a time. The checks take the output's lock (:func:`acquire`: ``fcntl.flock`` on ``.NAME.lock`` beside
it, held by the live process, so a killed one holds nothing); a second writer of the same output, in another
process, is refused with one line naming the first one's pid. The command line releases its locks when the verb
ends (:func:`release_locks`); the library's writers hold theirs while they run (:func:`output_lock`).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

from dynamo.errors import DynamoError
from dynamo.utils import temp_sibling

MARKER = ".dynamo-output.json"

_HELD: dict = {}     # lock key -> (fd, lock file, folders made for it)


def _lock_key(out) -> str:
    out = Path(os.path.abspath(str(out)))
    return os.path.join(os.path.realpath(out.parent), out.name)


def lock_path(out) -> Path:
    """The lock file of the output ``out``: ``.NAME.lock`` beside it (within the file-name limit)."""
    from dynamo.utils import sibling

    return sibling(Path(_lock_key(out)), ".", ".lock")


def _holder(path: Path) -> str:
    try:
        d = json.loads(path.read_text())
        return f"dynamo {d['verb']} (pid {int(d['pid'])})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another dynamo process"


def acquire(out, verb: str, name: str = "--out") -> bool:
    """Take the lock of the output ``out`` for this process; True when this call took it (False: this process
    holds it already, or the location cannot be written, where nothing will be written either). Another live
    process holding it is a DynamoError naming it. The lock stays until :func:`release` / :func:`release_locks`."""
    try:
        import fcntl
    except ImportError:                    # not POSIX: no lock
        return False
    key = _lock_key(out)
    if key in _HELD or int(os.environ.get("RANK", "0") or 0) != 0:   # under torchrun rank 0 holds it for all
        return False
    path = lock_path(out)
    made = []
    d = path.parent
    while not d.exists() and d != d.parent:
        made.append(d)
        d = d.parent
    try:
        for m in reversed(made):
            m.mkdir()
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                _remove_dirs(made)
                raise DynamoError(f"{name} {out} is being written by {_holder(path)} now; wait for it to finish or "
                                  "choose another path") from None
            try:
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)                   # its holder removed it as we opened it: take the new one
        try:                               # who holds it, for the refusal's message (a full disk: unsaid)
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps({"verb": verb, "pid": os.getpid()}).encode())
        except OSError:
            pass
    except OSError:
        _remove_dirs(made)                 # an unwritable location: nothing can be written there, no lock needed
        return False
    _HELD[key] = (fd, path, made)
    return True


def _remove_dirs(made) -> None:
    for m in made:                         # deepest first; only those left empty
        with contextlib.suppress(OSError):
            m.rmdir()


def release(out) -> None:
    """Release this process's lock of ``out`` (its lock file goes; folders made only for it too)."""
    held = _HELD.pop(_lock_key(out), None)
    if held is None:
        return
    fd, path, made = held
    with contextlib.suppress(OSError):
        path.unlink()                      # while still holding it: a waiter that opened it retries
    os.close(fd)
    _remove_dirs(made)


def release_locks() -> None:
    """Release every output lock this process holds (the command line, when a verb ends)."""
    for key in list(_HELD):
        release(key)


@contextlib.contextmanager
def output_lock(out, verb: str, name: str = "--out"):
    """Hold the lock of ``out`` for the block (unless this process holds it already, as the command line does)."""
    took = acquire(out, verb, name)
    try:
        yield
    finally:
        if took:
            release(out)


def read_marker(folder) -> dict | None:
    """The mark of a folder a verb made (``{"verb": ..., "outputs": [...]}``), or None."""
    p = Path(folder) / MARKER
    try:
        m = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) and isinstance(m.get("verb"), str) else None


def mark(folder, verb: str, outputs=None) -> None:
    """Mark ``folder`` as ``verb``'s own (atomically); ``outputs``: the names of the entries it wrote there."""
    from dynamo.utils import write_json

    m = {"verb": verb}
    if outputs is not None:
        m["outputs"] = sorted(set(outputs) - {MARKER})
    write_json(Path(folder) / MARKER, m)


def own_entries(folder) -> set[str]:
    """The entries of a marked folder that its verb wrote (as its mark lists them)."""
    m = read_marker(folder) or {}
    names = m.get("outputs") if isinstance(m.get("outputs"), list) else []
    return {n for n in names if isinstance(n, str) and n not in ("", ".", "..", MARKER) and "/" not in n
            and os.sep not in n}


def _entries(folder: Path) -> set[str]:
    """The folder's entries but dynamo's own bookkeeping: its marker, and output locks (``.NAME.lock`` holding
    dynamo's ``{"verb", "pid"}``: this process's, as when ``--out`` lies inside ``--video``, or a killed one's)."""
    return {p.name for p in folder.iterdir() if not _is_lock_file(p)} - {MARKER}


def _is_lock_file(p: Path) -> bool:
    if not (p.name.startswith(".") and p.name.endswith(".lock") and p.is_file()):
        return False
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(d, dict) and set(d) == {"verb", "pid"}


def _resolved(p) -> Path:
    return Path(os.path.abspath(str(p))).resolve()


def check_inputs(out, inputs=(), name: str = "--out") -> None:
    """Refuse an output equal to, inside, or containing one of ``inputs`` (paths that do not exist are skipped)."""
    o = _resolved(out)
    for i in inputs:
        if i is None or not Path(i).exists():
            continue
        r = _resolved(i)
        if o == r:
            raise DynamoError(f"{name} {out} is the input {i} itself; choose another {name}")
        if r in o.parents:
            raise DynamoError(f"{name} {out} is inside the input {i}; choose a folder outside it")
        if o in r.parents:
            raise DynamoError(f"{name} {out} contains the input {i}; choose a folder that does not hold it")


def check_output(out, *, verb: str, inputs=(), overwrite: bool = False, resume: bool = False,
                 whole: bool = False, name: str = "--out", lock: bool = True) -> str:
    """Apply the rule to the folder ``out`` before any work; returns "new", "empty" or "own" (or raises).

    ``lock``: take the output's lock (:func:`acquire`; a dry run that writes nothing does not).

    ``resume``: the verb continues its own earlier output (a marked folder is then accepted without --overwrite).
    ``whole``: the verb replaces the folder as a whole (an episode store): a marked folder holding entries the
    verb did not write is then refused too, as they would go with it.
    """
    out = Path(out)
    check_inputs(out, inputs, name)
    if lock:
        acquire(out, verb, name)
    if not out.exists() and not out.is_symlink():
        return "new"
    if not out.is_dir():
        raise DynamoError(f"{name} {out} is an existing file, not a folder; dynamo does not replace it, even with "
                          "--overwrite; choose another path")
    try:
        entries = _entries(out)
    except OSError as e:
        raise DynamoError(f"{name} {out}: cannot be read ({e.strerror or e})") from None
    if not entries:
        return "empty"
    m = read_marker(out)
    if m is None:
        raise DynamoError(f"{name} {out} already exists and holds files dynamo did not write; it is not replaced, "
                          "even with --overwrite; choose a new or empty folder")
    if m["verb"] != verb:
        raise DynamoError(f"{name} {out} was written by dynamo {m['verb']}, not dynamo {verb}; choose another folder")
    if not (overwrite or resume):
        more = " (or --resume to continue it)" if verb == "pretrain" else ""
        raise DynamoError(f"{name} {out} already exists; pass --overwrite{more} to replace dynamo's outputs in it")
    if whole:
        foreign = sorted(entries - own_entries(out))
        if foreign:
            raise DynamoError(f"{name} {out} holds files dynamo {verb} did not write ({', '.join(foreign[:3])}"
                              f"{', ...' if len(foreign) > 3 else ''}); move them out first: the folder is "
                              "replaced whole")
    return "own"


def claim_output(out, *, verb: str, inputs=(), overwrite: bool = False, resume: bool = False,
                 name: str = "--out") -> Path:
    """:func:`check_output`, then make the folder (when new) and mark it as ``verb``'s; returns its path.

    With ``overwrite`` (and no ``resume``) the outputs that the mark of an earlier run lists are removed first;
    nothing else in the folder is touched.
    """
    out = Path(out)
    state = check_output(out, verb=verb, inputs=inputs, overwrite=overwrite, resume=resume, name=name)
    if state == "own" and overwrite and not resume:
        remove_own(out, sorted(own_entries(out)))
        mark(out, verb)
    if state != "own":
        made = not out.exists()
        try:
            out.mkdir(parents=True, exist_ok=True)
            mark(out, verb)
        except OSError as e:
            if made:                       # a full disk: the folder made a moment ago goes again
                with contextlib.suppress(OSError):
                    out.rmdir()
            raise DynamoError(f"{name} {out}: cannot be written ({e.strerror or e})") from None
    return out


@contextlib.contextmanager
def claimed(out, *, verb: str, inputs=(), overwrite: bool = False, resume: bool = False, name: str = "--out"):
    """:func:`claim_output` for the duration of a verb: a folder it made and left empty is removed on failure."""
    out = Path(out)
    made = not out.exists()
    claim_output(out, verb=verb, inputs=inputs, overwrite=overwrite, resume=resume, name=name)
    try:
        yield out
    except BaseException:
        if made:
            with contextlib.suppress(OSError):
                if not _entries(out):
                    (out / MARKER).unlink(missing_ok=True)
                    out.rmdir()
        raise


def remove_own(out, names) -> None:
    """Remove the entries ``names`` of the marked folder ``out`` (the verb's own outputs); nothing else."""
    out = Path(out)
    for n in names:
        p = out / n
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()


def place_outputs(tmp, out, verb: str) -> None:
    """Move every entry of the finished folder ``tmp`` into ``out`` and mark ``out`` as ``verb``'s; ``tmp`` goes.

    ``out`` new or empty: ``tmp`` is renamed to it in one step. ``out`` made by ``verb``: each entry is replaced in
    one step (a folder entry through a rename), the entries of the earlier output that this one lacks are removed,
    and every entry the verb did not write stays. An entry of ``tmp`` whose name is taken by a file the verb did
    not write is refused (nothing is moved).
    """
    tmp, out = Path(tmp), Path(out)
    state = check_output(out, verb=verb, overwrite=True)
    new = _entries(tmp)
    if state != "own":
        mark(tmp, verb, new)
        if state == "empty":
            remove_own(out, [MARKER])
        os.replace(tmp, out)
        return
    old = own_entries(out)
    taken = sorted((new & _entries(out)) - old)
    if taken:
        raise DynamoError(f"{out}/{taken[0]} was not written by dynamo {verb}; move it away or choose another --out")
    mark(out, verb, old | new)          # a crash part way leaves every name that may be ours listed
    for n in sorted(new):
        src, dst = tmp / n, out / n
        if dst.is_dir() and not dst.is_symlink():
            trash = temp_sibling(dst, ".old")
            os.replace(dst, trash)
            os.replace(src, dst)
            shutil.rmtree(trash)
        else:
            os.replace(src, dst)
    remove_own(out, sorted(old - new))
    mark(out, verb, new)
    shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def building(out, verb: str):
    """Yield an empty folder beside ``out`` to write the outputs in; on success :func:`place_outputs` moves them
    into ``out``, on failure the folder goes and ``out`` is untouched."""
    out = Path(out)
    check_output(out, verb=verb, overwrite=True)
    tmp = temp_sibling(out)          # the temporaries of killed runs go first
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
    except OSError as e:
        raise DynamoError(f"{out}: cannot be written ({e.strerror or e})") from None
    try:
        yield tmp
        place_outputs(tmp, out, verb)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def check_file_output(out, *, verb: str, inputs=(), overwrite: bool = False, is_own=None,
                      name: str = "--out") -> None:
    """The rule for a verb whose output is one file: a new path is written; an existing file needs --overwrite and
    must be the verb's own (``is_own(path)`` says so); a folder there, or a file inside an input, is refused."""
    out = Path(out)
    check_inputs(out, inputs, name)
    acquire(out, verb, name)
    if not out.exists() and not out.is_symlink():
        return
    if out.is_dir():
        raise DynamoError(f"{name} {out} is an existing folder; give a file path")
    if not overwrite:
        raise DynamoError(f"{name} {out} already exists; pass --overwrite to replace it")
    if is_own is None or not is_own(out):
        raise DynamoError(f"{name} {out} was not written by dynamo {verb}; it is not replaced, even with "
                          "--overwrite; choose another path")


def input_paths(*specs) -> list[str]:
    """The paths named by input arguments: a path itself, or the PATH of ``NAME:PATH`` (encoder specs)."""
    out = []
    for s in specs:
        if not s:
            continue
        s = str(s)
        out.append(s)
        if ":" in s:
            out.append(s.split(":", 1)[1])
    return out
