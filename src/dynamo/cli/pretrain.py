"""dynamo pretrain: train an encoder with DynaMo (or a baseline objective) on a store.

``--time-limit S`` stops after the step during which S seconds have passed, with a checkpoint and no encoder
(exit 0); ``--resume`` finishes the run. ``--estimate N`` times N training steps and prints the expected time of
the run (and of what its checkpoint leaves), writing nothing. After each call that trained (a resumed or stopped
one too), ``RUN/curves.png`` is drawn from the whole of ``RUN/log.jsonl`` (:func:`dynamo.eval.plots.write_curves`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("pretrain", help="pretrain a visual encoder (DynaMo or a baseline) on demonstrations",
                       description="Pretrain an encoder on a dataset. Presets carry the paper's hyperparameters "
                                   "(Tables 7-10); any field can be overridden with --set FIELD=VALUE.")
    p.add_argument("--data", required=True, help="episode store (zarr folder)")
    p.add_argument("--preset", default="pusht", help="pusht | kitchen | blockpush | libero | xarm_kitchen | *_ft | toy")
    p.add_argument("--method", default="dynamo", help="dynamo | byol | byol_t | moco | tcn_sv | tcn_mv | mae | rpt | inverse_gt | dynamo_gt")
    p.add_argument("--ablation", default=None, help="Table 5: no_forward | no_inverse | no_bottleneck | no_cov | no_stopgrad | short_context")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--epochs", type=float, default=None)
    g.add_argument("--steps", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--arch", default=None, help="resnet18 (default) | small_cnn | vit_*")
    p.add_argument("--init", default=None, help="random (default), or imagenet[:PATH] to fine-tune torchvision's ImageNet weights "
                        "(no PATH: torchvision's weights API, cached under TORCH_HOME)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override any config field")
    p.add_argument("--out", default=None, help="run folder (default runs/<preset>-<method>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh in a run folder an earlier pretrain made (its own files go; others stay)")
    p.add_argument("--device", default=None, help="cpu | cuda | cuda:N (default: cuda when available)")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="stop after the step during which SECONDS have passed (checkpoint, no encoder); --resume finishes")
    p.add_argument("--estimate", type=int, default=None, metavar="STEPS",
                   help="time STEPS training steps (after 2 untimed ones), print the expected run time, write nothing")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true", help="print the final scalars as one JSON line")
    p.set_defaults(func=run)


def config_from_args(args):
    from dynamo.config import make_config, parse_sets

    overrides = parse_sets(args.set)
    for field, val in (("method", args.method), ("epochs", args.epochs), ("steps", args.steps),
                       ("batch_size", args.batch_size), ("lr", args.lr), ("arch", args.arch), ("init", args.init)):
        if val is not None:
            overrides[field] = val
    return make_config(args.preset, overrides, ablation=args.ablation, method_defaults=True)


def run(args) -> int:
    from dynamo.errors import DynamoError
    from dynamo.cli import print_json
    from dynamo.checkpoint import claim_run
    from dynamo.eval.plots import CURVES, CURVES_TAG, check_picture, discard_picture, write_curves
    from dynamo.train import Trainer, pretrain

    if args.time_limit is not None and not args.time_limit >= 0:
        raise DynamoError(f"--time-limit must be >= 0 seconds, got {args.time_limit}")
    if args.estimate is not None and args.estimate < 1:
        raise DynamoError(f"--estimate must be >= 1 step, got {args.estimate}")
    cfg = config_from_args(args)
    out = Path(args.out or f"runs/{cfg.preset}-{cfg.method}{'-' + args.ablation if args.ablation else ''}")
    if args.estimate:
        est = Trainer(cfg, args.data, out, device=args.device, progress=False).estimate(args.estimate)
        epochs = "" if cfg.steps else f" ({cfg.epochs:g} epochs of {est['steps_per_epoch']})"
        left = f", {_hms(est['remaining_seconds'])} left after step {est['done_steps']}" if est["done_steps"] else ""
        print(f"estimate on {est['device']} ({est['device_name']}): {est['sec_per_step'] * 1e3:.1f} ms/step, "
              f"{est['images_per_s']:.0f} images/s; {est['total_steps']} steps{epochs} -> expected "
              f"{_hms(est['expected_seconds'])}{left}")
        if args.json:
            print_json({"run": str(out), **est})
        return 0
    check_picture(out / CURVES, CURVES_TAG)  # a curves.png pretrain did not write: refused before anything is removed
    with claim_run(out, args.data, args.init, resume=args.resume, overwrite=args.overwrite):
        if args.overwrite:
            discard_picture(out / CURVES, CURVES_TAG)
        last = pretrain(cfg, args.data, out, resume=args.resume, device=args.device, progress=not args.no_progress,
                        max_seconds=args.time_limit)
    if int(os.environ.get("RANK", 0)) != 0:  # under torchrun only rank 0 reports: two ranks' lines would interleave
        return 0
    if last["finished"]:
        print(f"encoder written to {out}/encoder.safetensors (step {last['step']}, loss {last.get('loss', float('nan')):.4f}, "
              f"embed std {last.get('embed_std', float('nan')):.3f})")
    try:                                 # best effort: the training is done whatever becomes of its picture
        curves = write_curves(out)       # the whole run's log, the steps before a resume included
    except Exception as e:               # DynamoError, OSError, matplotlib's: one warning line, still exit 0
        why = str(e).splitlines()[0][:200] if str(e) else type(e).__name__
        print(f"pretrain: warning: {out / CURVES} not drawn ({why})", file=sys.stderr)
        curves = None
    if curves is not None:
        print(f"training curves drawn in {curves}")
    if args.json:
        print_json({"run": str(out), **last})
    return 0


def _hms(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"
