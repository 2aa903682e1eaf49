"""The `dynamo` command. Each verb lives in its own module here and defines ``add_parser(subparsers)``,
which registers a sub-parser with ``set_defaults(func=run)``; ``run(args)`` returns an exit code.

Errors meant for the user are raised as ``DynamoError`` and printed on one line, ``dynamo VERB: error: ...``
(exit 2); so are bad flags (:func:`dynamo.settings.check_flags`, before the verb runs) and the operating system's
refusals (an unwritable or read-only destination, a missing file: ``PATH: the problem``, also when a library
wrapped them in an exception of its own). Any other exception is a bug: one line with its type, its message and
a hint (exit 1); ``dynamo --debug VERB ...`` (``--debug`` anywhere on the line, or DYNAMO_DEBUG=1) shows the
traceback instead.
With ``--json`` a verb prints one JSON object as the last line of its output.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import os
import sys

from dynamo.errors import DynamoError
from dynamo.version import __version__

VERBS = [
    "collect",        # simulators + scripted experts -> EpisodeStore
    "import_",        # LeRobot / zarr / HDF5 / video -> EpisodeStore   (verb: import)
    "pretrain",       # Trainer(Objective) -> encoder checkpoint
    "probe",          # frozen embeddings -> state probes, kNN error (Fig. 2 as numbers)
    "train_policy",   # frozen embeddings -> policy                     (verb: train-policy)
    "eval",           # rollouts with the benchmark's metric, videos
    "eval_offline",   # held-out demonstrations: action error per dimension, plots  (verb: eval-offline)
    "export",         # encoder + policy as TorchScript / ONNX for a robot loop
    "reproduce",      # the paper's tables
    "quickstart",     # the main job on the embedded toy world
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dynamo", description="DynaMo: in-domain dynamics pretraining for visuo-motor control")
    p.add_argument("--version", action="version", version=f"dynamo {__version__}")
    p.add_argument("--debug", action="store_true", help="show the traceback of an unexpected error (any position)")
    sub = p.add_subparsers(dest="verb", metavar="VERB")
    for v in VERBS:
        importlib.import_module(f"dynamo.cli.{v}").add_parser(sub)
    return p


def print_json(obj) -> None:
    """The one JSON object a --json verb prints as its last line."""
    print(json.dumps(obj, default=float), flush=True)


# the operating system's refusals that are the user's to fix (a path they gave, a full disk), not bugs
USER_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOENT, errno.EEXIST,
               errno.ENOTDIR, errno.EISDIR, errno.ENOTEMPTY, errno.ENAMETOOLONG, errno.ELOOP, errno.EXDEV}


def os_error_line(e: BaseException, where: str | None = None) -> str | None:
    """The first OSError in ``e``'s chain (itself, then what caused it: zarr, for one, turns a refused write into a
    KeyError) as one line naming its path(s) and the problem; None when there is no refusal of the user's.
    ``where``: what to name when the error names no path (the verb's output: a write() on a full disk names none)."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in USER_ERRNOS:
            what = (e.strerror or os.strerror(e.errno)).lower()
            paths = [str(p) for p in (e.filename, e.filename2) if p is not None]
            if e.errno == errno.EACCES:
                what += " (not writable or readable by this user)"
            elif e.errno in (errno.EEXIST, errno.ENOTDIR) and paths and os.path.isfile(paths[0]):
                what = "is a file, not a folder"
            return f"{' -> '.join(paths)}: {what}" if paths else (f"{where}: {what}" if where else what)
        e = e.__cause__ or e.__context__
    return None


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("DYNAMO_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]   # accepted before or after the verb
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    verb = f"dynamo {args.verb}"
    background, hook = _background_errors()
    try:
        from dynamo.settings import check_flags

        check_flags(args)
        code = int(args.func(args) or 0)
        if background and code == 0:       # a library's writer thread (TensorBoard's) hit a full disk
            print(f"{verb}: error: {os_error_line(background[0], _output_of(args))}", file=sys.stderr)
            return 2
        return code
    except DynamoError as e:
        print(f"{verb}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{verb}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        line = os_error_line(e, _output_of(args))
        if debug or line is None:
            return _unexpected(verb, e, debug)
        print(f"{verb}: error: {line}", file=sys.stderr)
        return 2
    finally:
        import threading

        from dynamo.outputs import release_locks

        release_locks()        # the verb's output locks (dynamo.outputs.acquire)
        threading.excepthook = hook


def _output_of(args) -> str | None:
    out = getattr(args, "out", None)
    return f"writing --out {out}" if out else None


def _background_errors():
    """While a verb runs, a refused write in another thread (TensorBoard's event writer) is kept for one line at
    the end instead of a thread traceback; returns (the list it fills, the hook to restore)."""
    import threading

    seen, old = [], threading.excepthook

    def hook(a):
        if isinstance(a.exc_value, OSError) and a.exc_value.errno in USER_ERRNOS:
            seen.append(a.exc_value)
        else:
            old(a)

    threading.excepthook = hook
    return seen, old


def _unexpected(verb: str, e: BaseException, debug: bool) -> int:
    """A bug (or a case no check foresaw): the traceback with --debug, else one line and the hint (exit 1)."""
    if debug:
        import traceback

        traceback.print_exc()
        print(f"{verb}: error: unexpected {type(e).__name__} (the traceback above)", file=sys.stderr)
        return 1
    from dynamo.settings import one_line

    print(f"{verb}: error: unexpected {one_line(e, 300)} (rerun with --debug for the traceback)", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
