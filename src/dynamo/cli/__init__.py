"""The `dynamo` command. Each verb lives in its own module here and defines ``add_parser(subparsers)``,
which registers a sub-parser with ``set_defaults(func=run)``; ``run(args)`` returns an exit code.

Errors meant for the user are raised as ``DynamoError`` and printed on one line (exit 2).
With ``--json`` a verb prints one JSON object as the last line of its output.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from dynamo import DynamoError, __version__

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
    sub = p.add_subparsers(dest="verb", metavar="VERB")
    for v in VERBS:
        try:
            mod = importlib.import_module(f"dynamo.cli.{v}")
        except ModuleNotFoundError as e:
            if e.name == f"dynamo.cli.{v}":
                continue  # verb not built yet
            raise
        mod.add_parser(sub)
    return p


def print_json(obj) -> None:
    """The one JSON object a --json verb prints as its last line."""
    print(json.dumps(obj, default=float), flush=True)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except DynamoError as e:
        print(f"dynamo {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dynamo {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
